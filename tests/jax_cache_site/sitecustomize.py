"""Loaded at start-up by the Python subprocesses the tests start (tests/conftest.py puts this
directory on their ``PYTHONPATH``): where ``TASKRL_TEST_JAX_CACHE_WITHOUT_SCAN`` is set, JAX's
compilation-cache module gets the test session's cache without the eviction scan
(:mod:`jax_cache_without_scan`) as soon as it is imported. Processes that never import JAX
(Ray's own, for one) are untouched beyond this module's import."""

from __future__ import annotations

import importlib.abc
import importlib.machinery
import os
import sys
from collections.abc import Sequence
from types import ModuleType

ENV = "TASKRL_TEST_JAX_CACHE_WITHOUT_SCAN"
_MODULE = "jax._src.compilation_cache"


class _InstallAfterImport(importlib.abc.MetaPathFinder):
    """Finds JAX's compilation-cache module the normal way and, once it has run, installs
    the cache without the scan in it."""

    def find_spec(
        self, fullname: str, path: Sequence[str] | None, target: ModuleType | None = None
    ) -> importlib.machinery.ModuleSpec | None:
        if fullname != _MODULE:
            return None
        sys.meta_path.remove(self)
        spec = importlib.machinery.PathFinder.find_spec(fullname, path, target)
        if spec is None or spec.loader is None:
            return spec
        run_module = spec.loader.exec_module

        def exec_module(module: ModuleType) -> None:
            run_module(module)
            from jax_cache_without_scan import install

            install(module)

        spec.loader.exec_module = exec_module  # type: ignore[method-assign]
        return spec


if os.environ.get(ENV):
    sys.meta_path.insert(0, _InstallAfterImport())
