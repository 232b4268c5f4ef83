"""Shared test helpers: the "resume mid-run equals an uninterrupted run" check, XLA's
quick-compile setting and one JAX compilation cache for the whole session, and an opt-in log
of each test's JAX compile time."""

from __future__ import annotations

import json
import os
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import replace
from pathlib import Path
from typing import Any

import pytest

TEST_XLA_FLAGS = "--xla_backend_optimization_level=0"
"""XLA:CPU's code generation without LLVM optimisation, for the tests' processes and every
subprocess they start. Two thirds of the suite's time is XLA compiling tiny programs (mostly
LLVM; `TASKRL_COMPILE_LOG` below), which this makes about twice as fast, while the compiled
code runs slower (about 1.6x on a small GTrXL gradient) -- a good trade for tests, none for
training, so only the tests set it. Measured on the eight most compile-heavy test files (84
tests, 3 workers on 2 cores, one after the other twice): 529 / 498 s without, 377 / 317 s with
(0.68x). The same program, compiled with less effort: numbers may differ from an optimised
build's in the last bits, and every comparison in the tests is between runs under one setting.
Kept out when ``XLA_FLAGS`` already chooses an optimisation level."""
if "xla_backend_optimization_level" not in os.environ.get("XLA_FLAGS", ""):
    os.environ["XLA_FLAGS"] = f"{os.environ.get('XLA_FLAGS', '')} {TEST_XLA_FLAGS}".strip()

from taskrl.run import Run, read_metrics  # after XLA_FLAGS: jax reads them once

JAX_CACHE_SITE = Path(__file__).parent / "jax_cache_site"
"""The JAX cache without its eviction scan (``jax_cache_site/jax_cache_without_scan.py``) and
the ``sitecustomize.py`` that installs it in the subprocesses the tests start."""
sys.path.insert(0, str(JAX_CACHE_SITE))
import jax_cache_without_scan

CACHE_MIN_COMPILE_S = 0.0
"""Every compile is cached (JAX's default threshold is 1 s): a tiny trial's ~50 compiles of
0.05-0.3 s each are most of its start-up, and a cached one loads in a few milliseconds (a
tiny quickstart trial run twice as a subprocess here: 8.5 s, then 5.6 s)."""
CACHE_MAX_BYTES = jax_cache_without_scan.MAX_BYTES
"""The cache's size bound (a whole session writes about 50 MB: never reached). Setting one is
what turns on JAX's file lock around every cache read and write, so a process never reads an
entry another one is still writing; the eviction scan that comes with it is skipped in every
process of the session (``jax_cache_site/``)."""


EXTRA_WORKERS = 1
"""Workers beyond one per core for ``-n auto``: about a quarter of the suite's wall-clock is
spent waiting (subprocess start-up, sweep drivers, Ray nodes, killed-and-resumed runs), and
the extra worker fills it (2 cores, one run after the other beside the same niced job:
tests/sweeps + test_robustness + the ML10 trainer tests 324 s with 2 workers, 299 s with 3; the
whole suite 16:21 and 15:15 — on a machine whose speed drifts by about 10 % between runs)."""


@pytest.hookimpl(optionalhook=True)
def pytest_xdist_auto_num_workers(config: pytest.Config) -> int:
    """``-n auto`` (pyproject's addopts): the usable cores plus :data:`EXTRA_WORKERS`."""
    return len(os.sched_getaffinity(0)) + EXTRA_WORKERS


@pytest.fixture(scope="session", autouse=True)
def _jax_compilation_cache(tmp_path_factory: pytest.TempPathFactory) -> Iterator[None]:
    """A persistent JAX compilation cache in a session temporary directory, for this process
    and every ``taskrl`` subprocess the tests start (sweep trials, CLI runs, killed-and-resumed
    runs): the same learner step is compiled once per session instead of once per process.
    A cached executable is the one XLA would compile, so results are unchanged."""
    import jax
    from jax._src import compilation_cache

    if os.environ.get("PYTEST_XDIST_WORKER"):  # one cache for all pytest-xdist workers
        cache = tmp_path_factory.getbasetemp().parent / "jax_cache"
        cache.mkdir(exist_ok=True)
    else:
        cache = tmp_path_factory.mktemp("jax_cache")
    # A size bound turns on JAX's file lock (CACHE_MAX_BYTES); every process of the session
    # skips the directory scan that comes with it: this one through install(), subprocesses
    # through jax_cache_site/sitecustomize.py, which the PYTHONPATH below makes them load.
    settings = {"jax_compilation_cache_dir": str(cache),
                "jax_persistent_cache_min_compile_time_secs": CACHE_MIN_COMPILE_S,
                "jax_compilation_cache_max_size": CACHE_MAX_BYTES}
    env = {k.upper(): str(v) for k, v in settings.items()}
    python_path = os.environ.get("PYTHONPATH")
    env["PYTHONPATH"] = os.pathsep.join([str(JAX_CACHE_SITE), *filter(None, [python_path])])
    env["TASKRL_TEST_JAX_CACHE_WITHOUT_SCAN"] = "1"  # the switch sitecustomize.py reads (ENV)
    old_env = {k: os.environ.get(k) for k in env}
    old = {k: getattr(jax.config, k) for k in settings}
    os.environ.update(env)
    for k, v in settings.items():
        jax.config.update(k, v)
    jax_file_cache = compilation_cache.get_file_cache
    jax_cache_without_scan.install(compilation_cache)
    compilation_cache.reset_cache()
    yield
    compilation_cache.get_file_cache = jax_file_cache
    for k, v in old.items():
        jax.config.update(k, v)
    for k, v in old_env.items():
        if v is None:
            os.environ.pop(k, None)
        else:
            os.environ[k] = v
    compilation_cache.reset_cache()


COMPILE_LOG_ENV = "TASKRL_COMPILE_LOG"
"""Where to log compile time: with ``TASKRL_COMPILE_LOG=FILE python -m pytest`` every test
appends one JSON line ``{"test", "wall_s", "trace_s", "lower_s", "compile_s"}`` (seconds this
test's process spent tracing, lowering to MLIR and compiling in XLA or loading from the cache;
subprocesses the test starts are not counted) and the run ends with the test files that
compile most. For finding where the suite's time goes; off by default."""
COMPILE_EVENTS = {"/jax/core/compile/jaxpr_trace_duration": "trace_s",
                  "/jax/core/compile/jaxpr_to_mlir_module_duration": "lower_s",
                  "/jax/core/compile/backend_compile_duration": "compile_s"}
_compile_seconds: dict[str, float] = {}


def _on_jax_event(event: str, seconds: float, **_: Any) -> None:
    key = COMPILE_EVENTS.get(event)
    if key is not None:
        _compile_seconds[key] = _compile_seconds.get(key, 0.0) + seconds


_since_last_test: dict[str, float] = {"t": time.perf_counter()}
if os.environ.get(COMPILE_LOG_ENV):  # listen from the start, before any module fixture
    import jax.monitoring

    jax.monitoring.register_event_duration_secs_listener(_on_jax_event)


@pytest.fixture(autouse=True)
def _log_compile_time(request: pytest.FixtureRequest) -> Iterator[None]:
    """:data:`COMPILE_LOG_ENV`: one line per test, holding everything since the previous
    test of this process ended (so the first test of a file carries its module fixtures)."""
    path = os.environ.get(COMPILE_LOG_ENV)
    if not path:
        yield
        return
    yield
    now = time.perf_counter()
    row = {"test": request.node.nodeid, "wall_s": round(now - _since_last_test["t"], 3)}
    row.update({k: round(_compile_seconds.get(k, 0.0) - _since_last_test.get(k, 0.0), 3)
                for k in COMPILE_EVENTS.values()})
    _since_last_test.update({"t": now, **_compile_seconds})
    with open(path, "a") as f:
        f.write(json.dumps(row) + "\n")


def pytest_terminal_summary(terminalreporter: Any) -> None:
    """With :data:`COMPILE_LOG_ENV`: the 15 test files with the most compile time."""
    path = os.environ.get(COMPILE_LOG_ENV)
    if not path or not os.path.exists(path) or os.environ.get("PYTEST_XDIST_WORKER"):
        return
    files: dict[str, list[float]] = {}
    for line in Path(path).read_text().splitlines():
        row = json.loads(line)
        tot = files.setdefault(row["test"].split("::")[0], [0.0, 0.0])
        tot[0] += row["trace_s"] + row["lower_s"] + row["compile_s"]
        tot[1] += row["wall_s"]
    terminalreporter.section("JAX compile time per test file (TASKRL_COMPILE_LOG)")
    for name, (comp, wall) in sorted(files.items(), key=lambda kv: -kv[1][0])[:15]:
        terminalreporter.write_line(f"{comp:8.1f} s compiling of {wall:8.1f} s  {name}")


def metrics_without_time(run_dir: Path) -> list[dict[str, Any]]:
    """``metrics.jsonl`` rows without the wall-clock ``time/*`` fields."""
    return [{k: v for k, v in r.items() if not k.startswith("time/")}
            for r in read_metrics(run_dir)]


@pytest.fixture
def full_and_resumed(tmp_path) -> Callable[[Any], tuple[Run, Run]]:
    """``f(cfg) -> (full, resumed)``: ``full`` trained to ``cfg.total_steps`` in
    ``tmp_path/full``; ``resumed`` = a run trained to ``cfg.checkpoint_every`` in
    ``tmp_path/part``, given the full run's config and reopened with ``Run.resume`` (not yet
    trained further)."""

    def make(cfg: Any) -> tuple[Run, Run]:
        full = Run.create(cfg, tmp_path / "full")
        full.train(progress=False)
        Run.create(replace(cfg, total_steps=cfg.checkpoint_every), tmp_path / "part").train(
            progress=False)
        (tmp_path / "part" / "config.yaml").write_text(
            (tmp_path / "full" / "config.yaml").read_text())
        return full, Run.resume(tmp_path / "part")

    return make


@pytest.fixture
def resumed_metrics() -> Callable[[Path], list[dict[str, Any]]]:
    """:func:`metrics_without_time` as a fixture."""
    return metrics_without_time
