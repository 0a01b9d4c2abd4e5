"""Settings dataclasses with keyword overrides, without touching the caller's object."""

from __future__ import annotations

import dataclasses
from typing import TypeVar

S = TypeVar("S")


def with_overrides(settings: S, overrides: dict, what: str) -> S:
    """A copy of the ``settings`` dataclass with ``overrides`` applied; an unknown key raises
    ``ValueError`` naming it and the allowed ones (``what`` names the settings, e.g. "MPC")."""
    names = {f.name for f in dataclasses.fields(settings)}
    unknown = sorted(set(overrides) - names)
    if unknown:
        raise ValueError(f"unknown {what} setting {unknown[0]!r}; allowed: {sorted(names)}")
    return dataclasses.replace(settings, **overrides)
