"""JAX's file compilation cache minus its eviction scan, for the test session's processes.

The tests share one JAX cache directory between the pytest-xdist workers and every ``taskrl``
subprocess they start (tests/conftest.py). A size bound on it turns on JAX's file lock around
each read and write, so no process reads an entry another is still writing; but with a bound,
JAX's cache (``jax._src.lru_cache.LRUCache``) also lists the whole directory and reads every
entry's access-time file on each write, holding that lock: 0.22 s a write over a directory of
2000 entries (measured here), while every read of every process waits (a reader that waits
more than 10 s gives up and compiles again). The bound is never reached in a session (it writes
about 50 MB of 4 GiB), so skipping the scan changes nothing but the waiting.

:func:`install` puts this cache in place of JAX's in a ``jax._src.compilation_cache`` module;
the pytest processes call it from conftest.py, subprocesses from ``sitecustomize.py`` beside
this file (on their ``PYTHONPATH``).
"""

from __future__ import annotations

from types import ModuleType

from jax._src.lru_cache import LRUCache

MAX_BYTES = 4 * 2**30
"""The cache's size bound: what turns on JAX's file lock (never reached in a session)."""


class CacheWithoutScan(LRUCache):
    """``LRUCache`` (the same files, the same lock) whose eviction is a no-op."""

    def _evict_if_needed(self, *, additional_size: int = 0) -> None:
        return None


def file_cache_without_scan(path: str) -> tuple[LRUCache, str]:
    """Stands in for ``jax._src.compilation_cache.get_file_cache`` (same signature)."""
    return CacheWithoutScan(path, max_size=MAX_BYTES), path


def install(compilation_cache: ModuleType) -> None:
    """Make ``compilation_cache`` (JAX's module) open :class:`CacheWithoutScan` from now on
    (a cache already opened stays: call ``compilation_cache.reset_cache()`` after)."""
    compilation_cache.get_file_cache = file_cache_without_scan
