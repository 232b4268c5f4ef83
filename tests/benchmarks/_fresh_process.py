"""Run one comparison against Stable-Baselines3 in a fresh interpreter.

A pytest-xdist worker is a long-lived process that by the time it reaches an SB3 test may
hold a Ray client, JAX's thread pools and a dozen other native libraries from earlier test
files; PyTorch is then loaded beside all of them. CI stop 40 lost a worker to a native crash
during the first SB3 test of such a process (its stack was cut from the log; the file passes
on its own and after Ray, JAX and matplotlib in one script). A later local run caught the same
kind of crash in another test (tests/test_config_fields.py) with its stack: a segmentation fault
inside JAX's persistent-cache write (``compilation_cache.put_executable_and_time`` →
``executable.serialize()``), so torch is not needed for it and this isolation does not remove
it. What it does: the SB3 check runs in a clean child with faulthandler, and a crash there fails
that one test with its own stack instead of taking the worker and the rest of its files down.
"""

from __future__ import annotations

import faulthandler
import multiprocessing
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from typing import Any


def in_fresh_process(fn: Callable[..., Any], /, **kwargs: Any) -> Any:
    """``fn(**kwargs)`` in a spawned interpreter (the parent's ``sys.path`` and environment,
    so the benchmark modules, ``XLA_FLAGS`` and the session's JAX cache carry over)."""
    with ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn"),
                             initializer=faulthandler.enable) as pool:
        try:
            return pool.submit(fn, **kwargs).result()
        except BrokenProcessPool as e:
            raise AssertionError(
                f"{fn.__module__}.{fn.__name__} crashed its process (its stack is in the "
                "captured stderr above)") from e
