"""Ground floor: the few most recent results of a computation, kept by key.

The numeric modules keep a handful of values they are likely to be asked for again (the
linearisation at the point a solver evaluated last, the rank analysis of the same small
factor, a nominal model's default mask) under a key of everything the value depends on,
usually the bytes of the arrays it was computed from. ``Recent(size)`` is that list: the last
``size`` values put, most recent first, found by ``==`` on the key.
"""

from __future__ import annotations

from typing import Generic, TypeVar

__all__ = ["Recent"]

K = TypeVar("K")
V = TypeVar("V")


class Recent(Generic[K, V]):
    """The last ``size`` values put, by key (most recent first)."""

    def __init__(self, size: int) -> None:
        self.size = size
        self._items: list[tuple[K, V]] = []

    def get(self, key: K) -> V | None:
        """The value kept for ``key``, or None."""
        for k, value in self._items:
            if k == key:
                return value
        return None

    def put(self, key: K, value: V) -> None:
        """Keep ``value`` for ``key`` first; the oldest beyond ``size`` is dropped."""
        self._items = [(key, value), *self._items][: self.size]

    def clear(self) -> None:
        """Drop every kept value."""
        self._items = []
