"""A bounded cache of built operators, owned by whoever repeats work on one geometry.

Building an operator can cost more than applying it: the panel-aligned system's transfer
functions and the closed form's spectra (:class:`gazelayer.panel_aligned.PanelAlignedSystem`)
take about three times one closed-form solve. An :class:`OperatorCache` keeps such objects per
key (their geometry, grid sizes and eye), so that a caller that plans the same geometry again
pays for them once. It is an explicit object, never module state (docs/design.md "Operators and
geometry"): the runtime's decomposer owns one for its life, a benchmark or a study makes one and
passes it to :func:`gazelayer.planner.steps` / :func:`gazelayer.planner.run`, and a call without
one builds its operators afresh, as before.

Eviction (:attr:`Eviction.LEAST_RECENTLY_USED`, the only rule): at most ``max_entries`` objects
are kept; when a new one would exceed that, the one used (looked up or stored) longest ago is
dropped. Whatever an object memoises on itself (the system's spectra per order, device and dtype)
goes with it.

Keys are hashable values that determine the object completely: a frozen dataclass whose equality
is its construction arguments (the panel-aligned system is its own key), or a tuple of such values
tagged with the kind of object. The stack models of the forward model (:mod:`gazelayer.layers`)
can be kept in the same cache under ``("stack_model", geometry, front_hw, back_hw, focus, ...)``.
"""

from __future__ import annotations

import enum
import threading
from collections import OrderedDict
from collections.abc import Callable, Hashable
from dataclasses import dataclass
from typing import TypeVar

__all__ = ["Eviction", "CacheStats", "OperatorCache", "DEFAULT_MAX_ENTRIES"]

T = TypeVar("T")

#: The default bound: a few geometries (a panel-aligned system at 1440^2 with its symmetric
#: spectra holds about 0.1 GB).
DEFAULT_MAX_ENTRIES = 8


class Eviction(enum.Enum):
    """Which entry a full :class:`OperatorCache` drops."""

    #: the entry looked up or stored longest ago
    LEAST_RECENTLY_USED = "lru"


@dataclass(frozen=True)
class CacheStats:
    """Counts of an :class:`OperatorCache` since it was made.

    Attributes:
        hits: lookups that found their key.
        misses: lookups that built the object.
        evictions: entries dropped to keep the bound.
        entries: entries held now.
    """

    hits: int
    misses: int
    evictions: int
    entries: int


class OperatorCache:
    """Built operators per key, at most ``max_entries`` of them, least recently used dropped first
    (see the module docstring). Safe to share between threads: lookups are serialised, and an
    object is built at most once per miss.

    Args:
        max_entries: the bound (an int >= 1; default :data:`DEFAULT_MAX_ENTRIES`).
        eviction: the rule (:class:`Eviction`; one so far).
    """

    def __init__(
        self,
        max_entries: int = DEFAULT_MAX_ENTRIES,
        eviction: Eviction = Eviction.LEAST_RECENTLY_USED,
    ) -> None:
        if isinstance(max_entries, bool) or not isinstance(max_entries, int) or max_entries < 1:
            raise ValueError(f"max_entries must be an int >= 1, got {max_entries!r}")
        if not isinstance(eviction, Eviction):
            raise ValueError(f"eviction must be an Eviction, got {eviction!r}")
        self.max_entries = max_entries
        self.eviction = eviction
        self._entries: OrderedDict[Hashable, object] = OrderedDict()
        self._lock = threading.RLock()
        self._hits = self._misses = self._evictions = 0

    def get(self, key: Hashable, build: Callable[[], T]) -> T:
        """The object kept under ``key``, or ``build()`` kept under it (evicting per the rule)."""
        try:
            hash(key)
        except TypeError as e:
            raise TypeError(f"key must be hashable, got {type(key).__name__}: {e}") from None
        with self._lock:
            if key in self._entries:
                self._entries.move_to_end(key)
                self._hits += 1
                return self._entries[key]  # type: ignore[return-value]
            self._misses += 1
            value = build()
            self._entries[key] = value
            while len(self._entries) > self.max_entries:
                self._entries.popitem(last=False)
                self._evictions += 1
            return value

    def __contains__(self, key: Hashable) -> bool:
        with self._lock:
            return key in self._entries

    def __len__(self) -> int:
        with self._lock:
            return len(self._entries)

    def clear(self) -> None:
        """Drop every entry (the counts stay)."""
        with self._lock:
            self._entries.clear()

    @property
    def stats(self) -> CacheStats:
        """The counts so far."""
        with self._lock:
            return CacheStats(self._hits, self._misses, self._evictions, len(self._entries))

    def __repr__(self) -> str:
        s = self.stats
        return (
            f"OperatorCache(max_entries={self.max_entries}, eviction={self.eviction.name}, "
            f"entries={s.entries}, hits={s.hits}, misses={s.misses}, evictions={s.evictions})"
        )
