"""Run one comparison against Stable-Baselines3 in a fresh interpreter.

A pytest-xdist worker is a long-lived process that by the time it reaches an SB3 test may
hold a Ray client, JAX's thread pools and a dozen other native libraries from earlier test
files; PyTorch is then loaded beside all of them. CI stop 40 lost a worker to a native crash
on the first torch-using test of such a process (the file passes on its own and after Ray,
JAX and matplotlib in one script: not reproduced here). A spawned child starts clean, carries
faulthandler so a crash prints its own stack, and a crash fails the one test with that message
instead of taking the worker and the rest of its files down.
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
