"""A least-recently-used cache of GL objects that releases what it drops (cachetools' LRUCache underneath).

cachetools evicts through `popitem` when an insertion passes `maxsize`; `clear()` (which cachetools
implements on its own, without `popitem`) is made to go through it too, so every object that leaves goes
back to the driver at once instead of waiting for Python's garbage collector. GL thread only.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from cachetools import LRUCache


class ReleasingLRU(LRUCache):
    def __init__(self, maxsize: int, release: Callable[[Any], None] = lambda obj: obj.release()):
        super().__init__(maxsize=maxsize)
        self._release = release

    def popitem(self) -> tuple[Any, Any]:
        key, value = super().popitem()
        self._release(value)
        return key, value

    def clear(self) -> None:
        while self:
            self.popitem()
