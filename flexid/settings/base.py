"""Common base for config sections (defined in :mod:`flexid.schema`, so the core can use it too)."""

from __future__ import annotations

from flexid.schema import Section, cap

__all__ = ["Section", "cap"]
