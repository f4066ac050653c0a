"""A bounded LRU cache of pair results, limited in entries and in bytes.

Entries are whatever the state stores (a :class:`app.results.CachedPair`); their size is
what ``size_of`` says, measured once at insertion and again by :meth:`resize` when an entry
grows (its PNGs are rendered lazily). Not thread-safe on its own: the state calls it under
its lock.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Callable, Hashable
from dataclasses import dataclass
from typing import Generic, TypeVar

from app.config import CacheLimits

V = TypeVar("V")


@dataclass(frozen=True)
class CacheStats:
    entries: int
    bytes: int
    max_entries: int
    max_bytes: int
    hits: int
    misses: int
    evictions: int


class LruCache(Generic[V]):
    def __init__(self, limits: CacheLimits, size_of: Callable[[V], int]):
        self.limits = limits
        self.max_bytes = int(limits.max_mb * 1024 * 1024)
        self._size_of = size_of
        self._items: OrderedDict[Hashable, tuple[V, int]] = OrderedDict()
        self._bytes = 0
        self.hits = self.misses = self.evictions = 0

    def get(self, key: Hashable) -> V | None:
        item = self._items.get(key)
        if item is None:
            self.misses += 1
            return None
        self._items.move_to_end(key)
        self.hits += 1
        return item[0]

    def peek(self, key: Hashable) -> V | None:
        """The value without counting a hit or refreshing its age."""
        item = self._items.get(key)
        return None if item is None else item[0]

    def put(self, key: Hashable, value: V) -> None:
        self.discard(key)
        size = int(self._size_of(value))
        self._items[key] = (value, size)
        self._bytes += size
        self._evict(keep=key)

    def resize(self, key: Hashable) -> None:
        """Re-measure an entry that grew in place, then evict if over the limits."""
        item = self._items.get(key)
        if item is None:
            return
        size = int(self._size_of(item[0]))
        self._bytes += size - item[1]
        self._items[key] = (item[0], size)
        self._evict(keep=key)

    def discard(self, key: Hashable) -> None:
        item = self._items.pop(key, None)
        if item is not None:
            self._bytes -= item[1]

    def clear(self) -> None:
        self._items.clear()
        self._bytes = 0

    def keys(self) -> list[Hashable]:
        return list(self._items)

    def __contains__(self, key: Hashable) -> bool:
        return key in self._items

    def __len__(self) -> int:
        return len(self._items)

    def stats(self) -> CacheStats:
        return CacheStats(
            len(self._items),
            self._bytes,
            self.limits.max_entries,
            self.max_bytes,
            self.hits,
            self.misses,
            self.evictions,
        )

    def _evict(self, *, keep: Hashable) -> None:
        # The newest entry stays even if it alone exceeds the byte limit: a cache that
        # cannot hold the frame on screen would recompute it on every request.
        while len(self._items) > 1 and (
            len(self._items) > self.limits.max_entries or self._bytes > self.max_bytes
        ):
            oldest = next(iter(self._items))
            if oldest == keep:
                break
            _, size = self._items.pop(oldest)
            self._bytes -= size
            self.evictions += 1
