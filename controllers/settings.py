"""Settings dataclasses with keyword overrides, without touching the caller's object."""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING, Any, TypeVar

if TYPE_CHECKING:
    from _typeshed import DataclassInstance  # the protocol every dataclass satisfies

S = TypeVar("S", bound="DataclassInstance")


def with_overrides(settings: S, overrides: dict[str, Any], what: str) -> S:
    """A copy of the ``settings`` dataclass with ``overrides`` applied; an unknown key raises
    ``ValueError`` naming it and the allowed ones (``what`` names the settings, e.g. "MPC")."""
    names = {f.name for f in dataclasses.fields(settings)}
    unknown = sorted(set(overrides) - names)
    if unknown:
        raise ValueError(f"unknown {what} setting {unknown[0]!r}; allowed: {sorted(names)}")
    return dataclasses.replace(settings, **overrides)
