"""The bounded operator cache (gazelayer.opcache): least recently used dropped first."""

from __future__ import annotations

import threading

import pytest

from gazelayer.opcache import CacheStats, Eviction, OperatorCache


def test_builds_once_per_key():
    cache = OperatorCache(max_entries=3)
    calls = []

    def build(v):
        calls.append(v)
        return [v]

    a = cache.get(("k", 1), lambda: build(1))
    assert cache.get(("k", 1), lambda: build(99)) is a
    assert calls == [1] and ("k", 1) in cache and len(cache) == 1
    assert cache.stats == CacheStats(hits=1, misses=1, evictions=0, entries=1)


def test_least_recently_used_is_dropped():
    cache = OperatorCache(max_entries=2)
    assert cache.eviction is Eviction.LEAST_RECENTLY_USED
    cache.get("a", lambda: 1)
    cache.get("b", lambda: 2)
    cache.get("a", lambda: 0)  # a is now the most recent
    cache.get("c", lambda: 3)  # drops b
    assert "a" in cache and "c" in cache and "b" not in cache
    assert cache.get("b", lambda: 4) == 4  # rebuilt; drops a
    assert "a" not in cache and len(cache) == 2
    assert cache.stats.evictions == 2 and cache.stats.misses == 4 and cache.stats.hits == 1
    cache.clear()
    assert len(cache) == 0 and cache.stats.misses == 4
    assert "max_entries=2" in repr(cache)


def test_threads_share_one_build():
    cache = OperatorCache()
    calls = []
    lock = threading.Lock()

    def build():
        with lock:
            calls.append(1)
        return object()

    out = []
    threads = [threading.Thread(target=lambda: out.append(cache.get("k", build))) for _ in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(calls) == 1 and all(o is out[0] for o in out)


@pytest.mark.parametrize("bad", [0, -1, 1.5, True, "3"])
def test_bad_bound(bad):
    with pytest.raises(ValueError, match="max_entries"):
        OperatorCache(max_entries=bad)


def test_bad_arguments():
    with pytest.raises(ValueError, match="eviction"):
        OperatorCache(eviction="lru")
    with pytest.raises(TypeError, match="hashable"):
        OperatorCache().get(["unhashable"], lambda: 1)
