"""Common base for config sections (defined in :mod:`flexid.schema`, so the core can use it too)."""

from __future__ import annotations

from pydantic import AfterValidator

from flexid.schema import Section, cap

__all__ = ["Section", "cap", "distinct", "physical"]


def physical(low: float, high: float, unit: str, what: str) -> AfterValidator:
    """The range of values flexid accepts for a physical quantity, named in the message.

    Use as ``Annotated[float, physical(1e-3, 100.0, "m", "a beam length")]``; the message reads
    ``must be in [0.001, 100] m (the physical range flexid accepts for a beam length), got 1e+308``.
    The ranges are wide (any laboratory or industrial beam fits) and keep every derived quantity
    (EI, ρA, λ², the FD matrices) far from floating-point overflow.
    """

    def check(v):
        if not low <= v <= high:
            raise ValueError(f"must be in [{low:g}, {high:g}] {unit} (the physical range flexid accepts for {what})")
        return v

    return AfterValidator(check)


def distinct(key: str) -> AfterValidator:
    """A list whose items must not repeat: ``Annotated[list[str], distinct("plants")]``; the message reads
    ``plants must not repeat, got ['fd', 'fd']``."""

    def check(v):
        if len(set(v)) != len(v):
            raise ValueError(f"{key} must not repeat, got {v}")
        return v

    return AfterValidator(check)
