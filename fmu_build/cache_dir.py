"""The project's build cache folder (compiled binaries, host libraries, DAQP's sources, FMUs)."""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["default_cache_dir"]


def default_cache_dir() -> Path:
    """``$TCP_MUSCLE_CACHE`` or ``$XDG_CACHE_HOME/tcp-muscle`` (``~/.cache/tcp-muscle``): the
    project's build cache (the FMU cache of :mod:`tcp_muscle.runtime.cache` is in it too)."""
    env = os.environ.get("TCP_MUSCLE_CACHE")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "tcp-muscle"
