"""The result cache is bounded in entries and in bytes, evicting the least recently used."""

from __future__ import annotations

from app.cache import LruCache
from app.config import CacheLimits


def make(max_entries: int, max_mb: float) -> LruCache[bytes]:
    return LruCache(CacheLimits(max_entries=max_entries, max_mb=max_mb), size_of=len)


def test_entry_limit_evicts_least_recently_used():
    c = make(2, 1.0)
    c.put("a", b"1")
    c.put("b", b"2")
    assert c.get("a") == b"1"  # refresh a
    c.put("c", b"3")
    assert "b" not in c and "a" in c and "c" in c
    assert c.stats().evictions == 1


def test_byte_limit_evicts_until_under_the_limit():
    mb = 1024 * 1024
    c = make(100, 1.0)
    c.put("a", b"x" * (mb // 2))
    c.put("b", b"x" * (mb // 2))
    assert len(c) == 2
    c.put("c", b"x" * (mb // 2))
    assert c.keys() == ["b", "c"] and c.stats().bytes == mb


def test_an_entry_larger_than_the_limit_is_kept_alone():
    c = make(4, 0.5)
    c.put("a", b"1")
    c.put("big", b"x" * (1024 * 1024))
    assert c.keys() == ["big"]


def test_resize_remeasures_an_entry_that_grew():
    store = {"v": bytearray(b"12")}
    c = LruCache(CacheLimits(max_entries=4, max_mb=1.0), size_of=len)
    c.put("k", store["v"])
    store["v"].extend(b"345")
    c.resize("k")
    assert c.stats().bytes == 5


def test_hits_and_misses_are_counted_but_peek_is_not():
    c = make(2, 1.0)
    c.put("a", b"1")
    c.get("a")
    c.get("zz")
    c.peek("a")
    s = c.stats()
    assert (s.hits, s.misses) == (1, 1)
