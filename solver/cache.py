# SPDX-License-Identifier: GPL-3.0-or-later
"""Built CasADi functions and solvers, shared by content: a bounded, thread-safe cache keyed by a model's
fingerprint (a hash of its numbers, Model.fingerprint) and what was built from it.

Nothing here holds a Model: two models with the same numbers share their built functions, and a model that is
dropped is freed. Least recently used models (and, within one model, least recently used entries) are evicted
past the bounds, so a sweep over many bodies keeps memory bounded.
"""
from __future__ import annotations

import threading
from collections import OrderedDict
from collections.abc import Callable, Hashable, Iterator
from contextlib import contextmanager
from typing import Any, TypeVar

__all__ = ["cached", "clear", "stats", "SolverPool", "MAX_MODELS", "MAX_ENTRIES_PER_MODEL"]

MAX_MODELS = 8                  # models (distinct fingerprints) whose functions are kept
MAX_ENTRIES_PER_MODEL = 64      # built objects per model (FK, RNEA per load structure, kernels, NLPs, ...)

T = TypeVar("T")

_lock = threading.RLock()
_store: "OrderedDict[str, OrderedDict[Hashable, Any]]" = OrderedDict()
_building: dict[tuple[str, Hashable], threading.Lock] = {}
_counts = {"hits": 0, "builds": 0, "evictions": 0}


def cached(fingerprint: str, key: Hashable, build: Callable[[], T]) -> T:
    """The object stored for (fingerprint, key), built by `build()` on first use. Two threads asking for the same
    missing entry build it once; different entries build concurrently."""
    with _lock:
        entries = _store.get(fingerprint)
        if entries is not None and key in entries:
            _store.move_to_end(fingerprint)
            entries.move_to_end(key)
            _counts["hits"] += 1
            return entries[key]
        gate = _building.setdefault((fingerprint, key), threading.Lock())
    with gate:
        with _lock:                                    # another thread may have built it meanwhile
            entries = _store.get(fingerprint)
            if entries is not None and key in entries:
                _counts["hits"] += 1
                return entries[key]
        value = build()
        with _lock:
            entries = _store.setdefault(fingerprint, OrderedDict())
            _store.move_to_end(fingerprint)
            entries[key] = value
            _counts["builds"] += 1
            while len(entries) > MAX_ENTRIES_PER_MODEL:
                entries.popitem(last=False)
                _counts["evictions"] += 1
            while len(_store) > MAX_MODELS:
                _, dropped = _store.popitem(last=False)
                _counts["evictions"] += len(dropped)
            _building.pop((fingerprint, key), None)
        return value


def clear() -> None:
    """Drop every built object (they are rebuilt on next use)."""
    with _lock:
        _store.clear()


def stats() -> dict[str, int]:
    """Cache counters: hits, builds, evictions, and the models and entries held now."""
    with _lock:
        return {**_counts, "models": len(_store), "entries": sum(len(e) for e in _store.values())}


class SolverPool:
    """Instances of one CasADi solver (nlpsol) for concurrent solves. A solver object must not be called from two
    threads at once (its working memory is shared: CasADi crashes), while separate instances run in parallel and
    cost a few ms to make from the same prebuilt functions. checkout() lends a free instance, making one if none
    is free, so a pool holds as many as were ever used at once."""

    def __init__(self, make: Callable[[], Any]) -> None:
        self._make = make
        self._free = [make()]
        self._lock = threading.Lock()

    @contextmanager
    def checkout(self) -> Iterator[Any]:
        with self._lock:
            instance = self._free.pop() if self._free else None
        if instance is None:
            instance = self._make()
        try:
            yield instance
        finally:
            with self._lock:
                self._free.append(instance)
