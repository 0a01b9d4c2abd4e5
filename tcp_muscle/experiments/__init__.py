"""Experiments (layer 4): step responses (:mod:`.step`), closed-loop tracking runs
(:mod:`.loop`), their scenarios (:mod:`.scenarios`), summaries, CSV and PNG outputs, and the
end-to-end demo (:mod:`.demo`)."""
