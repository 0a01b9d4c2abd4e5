"""The FMU build cache: one FMU per parameter set, causality and builder source, built once with
:func:`tcp_muscle.fmu_build.build.build_fmu` and reused."""

from __future__ import annotations

import hashlib
import os
import sys
import tempfile
from pathlib import Path

from tcp_muscle.fmu_build.cache_dir import default_cache_dir
from tcp_muscle.model import Params


def cached_fmu(p: Params, causality: str = "isotonic", cache_dir: Path | None = None,
               drive: str = "power") -> Path:
    """The FMU of ``p`` built by ``tcp_muscle.fmu_build.build.build_fmu``, reused when cached.

    The cache key hashes the parameters, the causality, the drive (``"power"``, ``"voltage"``
    or ``"current"``: the heating input) and the builder and model sources.
    """
    from tcp_muscle.fmu_build.build import build_fmu, source_digest

    cache = Path(cache_dir) if cache_dir is not None else default_cache_dir()
    tag = causality if drive == "power" else f"{causality}_{drive}"
    key = hashlib.sha256((p.to_json() + tag + source_digest()).encode())
    target = cache / "fmu" / f"tcp_muscle_{tag}_{key.hexdigest()[:20]}.fmu"
    if target.is_file():
        return target
    target.parent.mkdir(parents=True, exist_ok=True)
    if sys.stderr.isatty():   # a person waits: say why the first run of a model is slower
        print(f"tcp-muscle: building the {tag.replace('_', ', ')} FMU of these parameters "
              f"(once, about 10 s; cached in {cache / 'fmu'})", file=sys.stderr, flush=True)
    with tempfile.TemporaryDirectory(dir=target.parent) as tmp:
        built = Path(build_fmu(Path(tmp) / target.name, params=p, causality=causality,
                               drive=drive))
        os.replace(built, target)  # atomic: concurrent builders leave one complete file
    return target
