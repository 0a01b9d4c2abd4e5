"""The paper reproduction (layer 4): Figs. 12-24 and the claim-by-claim table
(:mod:`.reproduce`)."""
