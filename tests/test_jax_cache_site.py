"""The test session's JAX compilation cache (tests/conftest.py, tests/jax_cache_site/): every
process uses the cache without the eviction scan, subprocesses included."""

from __future__ import annotations

import os
import subprocess
import sys

import jax_cache_without_scan

PROBE = """
import jax
from jax._src import compilation_cache
jax.jit(lambda x: x * 3.0)(jax.numpy.ones(4)).block_until_ready()
cache = compilation_cache._cache
print(compilation_cache.get_file_cache.__name__, type(cache).__name__, cache.max_size)
"""


def test_this_process_and_subprocesses_use_the_cache_without_scan() -> None:
    from jax._src import compilation_cache

    assert compilation_cache.get_file_cache is jax_cache_without_scan.file_cache_without_scan
    out = subprocess.run([sys.executable, "-c", PROBE], capture_output=True, text=True,
                         check=True, timeout=120).stdout.split()
    assert out == ["file_cache_without_scan", "CacheWithoutScan",
                   str(jax_cache_without_scan.MAX_BYTES)]
    assert os.environ["JAX_COMPILATION_CACHE_DIR"]


def test_the_cache_writes_without_scanning_and_reads_back(tmp_path) -> None:
    cache = jax_cache_without_scan.CacheWithoutScan(str(tmp_path), max_size=1000)
    cache.put("a", b"x" * 600)
    cache.put("b", b"y" * 600)  # over the bound: JAX's LRUCache would evict "a"
    assert cache.get("a") == b"x" * 600 and cache.get("b") == b"y" * 600
