"""``taskrl sweep``: a grid of config values × seeds on a sweep backend, resumable.

    taskrl sweep PRESET [key=value ...] --seeds N [--grid key=v1,v2 ...] [--backend local|ray]
                 [--address ADDR] [--cpus-per-trial C] [--jobs J] [--out DIR] [--vectorize]
    taskrl sweep --resume SWEEP_DIR [--backend ...] [--address ...]

The sweep directory layout and its manifest are described in :mod:`taskrl.sweeps.plan`.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path
from typing import Any

from taskrl.errors import TaskRLError
from taskrl.stop import EXIT_STOPPED, RunStopped
from taskrl.sweeps.base import SweepBackend, TrialResult, TrialState, default_jobs, run_trials
from taskrl.sweeps.plan import (
    SweepPlan,
    load_plan,
    parse_grid,
    plan_sweep,
    resumable_trials,
    split_values,
)


def add_sweep_arguments(s: argparse.ArgumentParser) -> None:
    """The ``taskrl sweep`` flags (cli.py builds the parser)."""
    s.add_argument("preset", nargs="?", help="preset to sweep (not with --resume)")
    s.add_argument("overrides", nargs="*", metavar="key=value",
                   help="fixed overrides for every trial (put them before --grid)")
    s.add_argument("--seeds", type=int, default=3, help="seeds per grid point (default 3)")
    s.add_argument("--first-seed", type=int, default=0)
    s.add_argument("--grid", nargs="+", action="extend", default=[], metavar="key=v1,v2",
                   help="config values to sweep, each key with two or more values a grid axis "
                   "(tuple values in brackets: hidden=[64,64],[128,128]); trials = product x "
                   "seeds; a key=value with one value is a fixed override wherever it stands")
    s.add_argument("--jobs", type=int, default=None, help="trials at once (local default: half "
                   "the cores / --cpus-per-trial; ray default: as many as the cluster fits)")
    s.add_argument("--out", default=None, help="sweep dir (default runs/PRESET-sweep-STAMP)")
    s.add_argument("--backend", default=None, help="where trials run: local (default) or ray "
                   "(`taskrl list sweep-backends`)")
    s.add_argument("--address", default=None, help="ray: the cluster's head (host:port or "
                   "auto; its token via RAY_AUTH_TOKEN_PATH); default: start a local Ray")
    s.add_argument("--cpus-per-trial", type=float, default=None,
                   help="CPUs each trial reserves (default 1)")
    s.add_argument("--max-retries", type=int, default=3,
                   help="ray: restarts of a trial whose node or process died (default 3)")
    s.add_argument("--vectorize", action="store_true", help="hindsight presets: all seeds of a "
                   "grid point in one vectorised process on this machine")
    s.add_argument("--resume", default=None, metavar="SWEEP_DIR",
                   help="continue a sweep whose driver stopped; finished trials are not rerun")


def split_grid_tokens(items: list[str]) -> tuple[list[str], list[str]]:
    """The ``--grid`` tokens → (axes: ``key=v1,v2,...`` with two or more values, fixed
    overrides: ``key=value`` with one), so an override written after ``--grid`` stays an
    override instead of silently becoming a one-point axis."""
    axes, fixed = [], []
    for item in items:
        key, sep, raw = item.partition("=")
        values = split_values(raw) if sep and raw.strip() else []
        if len(values) == 1:  # brackets of a tuple value dropped: hidden=[8,8] → hidden=8,8
            fixed.append(f"{key}={values[0]}")
        else:
            axes.append(item)
    return axes, fixed


def _make_backend(name: str, args: argparse.Namespace) -> SweepBackend:
    from taskrl.registry import SWEEP_BACKENDS

    cpus = args.cpus_per_trial
    if cpus is not None and cpus <= 0:
        raise TaskRLError(f"--cpus-per-trial must be positive, got {cpus}")
    SWEEP_BACKENDS.get(name)  # unknown name: the registry's one-line error
    if name == "ray":
        return SWEEP_BACKENDS.make("ray", jobs=args.jobs, address=args.address,
                                   cpus_per_trial=cpus or 1.0, max_retries=args.max_retries)
    if args.address is not None:
        raise TaskRLError("--address is for --backend ray")
    jobs = args.jobs
    if jobs is None:
        jobs = default_jobs() if cpus is None else max(1, int((os.cpu_count() or 1) // cpus))
    return SWEEP_BACKENDS.make(name, jobs=jobs)


def _new_plan(args: argparse.Namespace) -> SweepPlan:
    if not args.preset:
        raise TaskRLError("give a PRESET to sweep, or --resume SWEEP_DIR")
    if args.seeds < 1:
        raise TaskRLError(f"--seeds must be at least 1, got {args.seeds}")
    axes, fixed = split_grid_tokens(args.grid)
    grid = parse_grid(axes)
    overrides = [*args.overrides, *fixed]
    root = Path(args.out or f"runs/{args.preset}-sweep-{time.strftime('%Y%m%d-%H%M%S')}")
    if root.exists() and (not root.is_dir() or any(root.iterdir())):
        raise TaskRLError(f"sweep dir {root} already exists; pick another --out, or continue it "
                          f"with `taskrl sweep --resume {root}`")
    seeds = list(range(args.first_seed, args.first_seed + args.seeds))
    return plan_sweep(root, args.preset, overrides, grid, seeds,
                      backend=args.backend or "local", vectorize=args.vectorize)


def run_sweep(args: argparse.Namespace) -> int:
    if args.resume:
        if args.preset or args.overrides or args.grid or args.vectorize:
            raise TaskRLError("--resume continues the sweep its manifest describes; give only "
                              "--resume SWEEP_DIR (and --backend / --address / --jobs)")
        plan = load_plan(Path(args.resume))
        if args.backend:
            plan.backend = args.backend
        trials, done = resumable_trials(plan)
        print(f"resuming sweep {plan.root}: {len(done)} of {len(plan.trials)} trials done "
              f"(not rerun), {len(trials)} to run")
    else:
        plan = _new_plan(args)
        trials = [plan.trial(t, resume=False) for t in plan.trials]
    if plan.vectorize:
        return _run_vectorized(plan)
    backend = _make_backend(plan.backend, args)
    connect = getattr(backend, "connect", None)
    if connect is not None and trials:
        connect()  # a cluster that refuses us: the error before anything is written
    plan.write()

    def on_change(r: TrialResult) -> None:
        plan.record(r)
        plan.write()

    results = run_trials(backend, trials, on_change=on_change) if trials else []
    for r in results:
        plan.record(r)
    plan.write()
    print(f"sweep dir: {plan.root}\nreport:    taskrl report {plan.root}")
    stopped = [r.trial.name for r in results if r.state is TrialState.STOPPED]
    if stopped:  # a stop signal, passed on to the trials: each checkpointed
        print(f"taskrl: sweep stopped ({len(stopped)} trials checkpointed or not started); "
              f"continue with `taskrl sweep --resume {plan.root}`", file=sys.stderr)
        return EXIT_STOPPED
    failed = [r.trial.name for r in results if r.state is not TrialState.DONE]
    if failed:
        raise TaskRLError(f"{', '.join(failed)} failed; their logs are in {plan.root}; continue "
                          f"with `taskrl sweep --resume {plan.root}`")
    return 0


def _run_vectorized(plan: SweepPlan) -> int:
    """``--vectorize``: every grid point's seeds in one call of
    ``taskrl.trainers.hindsight_vectorized.run_vectorized`` (plan4 interface 2), on this
    machine, into the usual ``SWEEP_DIR/<trial>/`` run dirs. ``--resume`` calls it again for
    the points not done: it resumes the run dirs it finds (exactly, as one group)."""
    from taskrl.config import GHConfig
    from taskrl.presets import get_preset

    if plan.backend != "local":
        raise TaskRLError("--vectorize runs a grid point's seeds in one process on this "
                          "machine; drop --backend " + plan.backend)
    if not isinstance(get_preset(plan.preset), GHConfig):
        raise TaskRLError(f"--vectorize is for hindsight presets (a GHConfig); {plan.preset} is "
                          f"a {type(get_preset(plan.preset)).__name__}; drop --vectorize")
    try:
        from taskrl.trainers.hindsight_vectorized import run_vectorized
    except ImportError as exc:
        raise TaskRLError(f"--vectorize needs taskrl.trainers.hindsight_vectorized."
                          f"run_vectorized, which this install lacks ({exc}); drop --vectorize"
                          ) from None
    plan.write()
    fixed = dict(o.split("=", 1) for o in plan.overrides)
    for point in plan.points() or [{}]:
        mine = [t for t in plan.trials if t.params == point]
        if all(t.state == "done" for t in mine):
            continue
        overrides: dict[str, Any] = {**fixed, **point}
        run_dirs = [plan.root / t.name for t in mine]
        print(f"vectorised: {plan.preset} {' '.join(f'{k}={v}' for k, v in overrides.items())} "
              f"seeds {[t.seed for t in mine]} -> {', '.join(map(str, run_dirs))}", flush=True)
        for t in mine:
            t.state = "running"
        plan.write()
        try:
            run_dirs = run_vectorized(plan.preset, [t.seed for t in mine], plan.root, overrides,
                                      run_dirs=run_dirs)
        except BaseException as exc:
            for t in mine:  # a stop signal: every seed checkpointed (taskrl.stop)
                t.state = "stopped" if isinstance(exc, RunStopped) else "failed"
            plan.write()
            raise
        for t, run_dir in zip(mine, run_dirs, strict=True):
            t.state, t.run_dir = "done", Path(run_dir).resolve().relative_to(
                plan.root.resolve()).as_posix()
        plan.write()
    print(f"sweep dir: {plan.root}\nreport:    taskrl report {plan.root}")
    return 0
