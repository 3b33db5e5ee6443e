"""Named registries of the extension points: excitations (``plant.excitation.EXCITATIONS``), costs
(``control.cost.COSTS``), optimisers (``optim.OPTIMIZERS``), input shapers (``control.shaping.SHAPERS``, and
``JOINT_SHAPERS`` for the LP shaper) and recording formats (``ingest.FORMATS``).

A registry maps a name to an entry object. Settings derive their allowed values from the
registries when a config is validated (:func:`flexid.settings.config_model`), so a new entry
registered before validation is accepted everywhere by name, without editing the package.
"""

from __future__ import annotations

from typing import Generic, Iterator, TypeVar

T = TypeVar("T")


class Registry(Generic[T]):
    """An ordered ``name → entry`` table; :attr:`version` changes on every registration.

    Parameters
    ----------
    kind : str
        What the entries are ("excitation", "cost", "optimizer"), for messages.
    """

    def __init__(self, kind: str):
        self.kind = kind
        self._entries: dict[str, T] = {}
        self.version = 0

    def register(self, name: str, entry: T, *, replace: bool = False) -> T:
        """Add ``entry`` under ``name``; a second registration of a name needs ``replace=True``."""
        if not name.isidentifier():
            raise ValueError(f"{self.kind} name must be an identifier, got {name!r}")
        if name in self._entries and not replace:
            raise ValueError(f"{self.kind} {name!r} is already registered")
        self._entries[name] = entry
        self.version += 1
        return entry

    def unregister(self, name: str) -> None:
        """Remove ``name`` (for tests that register a temporary entry)."""
        del self._entries[name]
        self.version += 1

    def __getitem__(self, name: str) -> T:
        try:
            return self._entries[name]
        except KeyError:
            raise KeyError(f"unknown {self.kind} {name!r}; registered: {', '.join(self._entries)}") from None

    def __contains__(self, name: object) -> bool:
        return name in self._entries

    def __iter__(self) -> Iterator[str]:
        return iter(self._entries)

    def names(self) -> tuple[str, ...]:
        """Registered names in registration order."""
        return tuple(self._entries)

    def items(self):
        return self._entries.items()
