"""Sweep overhead of the Ray backend (issue 13 item 5): the same 4-trial sweep on the local
process pool and on a local Ray, side by side in one invocation.

    python benchmarks/sweep_overhead.py [--trials 4] [--jobs 2] [--steps 250] [--repeats 2]
                                        [--first local|ray] [--no-warmup]

Each sweep is ``--trials`` quickstart runs (seeds 0..trials-1, small nets, ``--steps`` env
steps), ``--jobs`` at a time. The Ray sweep's wall clock includes starting and stopping Ray
(``ray.init`` with ``--jobs`` CPUs, no dashboard), one actor per trial and the file sync that
brings every run dir home. After an untimed 1-trial warm-up sweep on each backend, sweeps run
in ABBA order (local, ray, ray, local for ``--repeats 2``) so a drift in the machine's load
hits both alike. Reports

    ray_overhead_fraction = (mean Ray wall clock - mean local wall clock) / mean local wall clock

(goal <= 0.10), and checks that each seed's metrics are the same under both backends. On a
shared, overloaded machine the sweep wall clocks move with other people's load by more than
Ray's cost, so it also reports Ray's fixed cost from the time *outside* trials (sweep wall clock
minus the trials' wall clocks / jobs: start-up, actor starts, syncing, shut-down):

    ray_fixed_overhead_fraction = (Ray's - local pool's mean time outside trials) / mean local wall

Writes ``benchmarks/results/sweep_overhead.json`` and ``.md``.
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from _results import PACKAGES, Recorder, md_table

from taskrl.run import read_metrics
from taskrl.sweeps import LocalBackend, RayBackend, TrialState, run_trials, seed_trials

GOAL = 0.10


def _overrides(steps: int) -> list[str]:
    return [f"total_steps={steps}", "warmup_steps=100", "hidden=16,16", "batch_size=32",
            "updates_per_loop=2", "n_candidates=5", "cache_size=10",
            f"eval_every={max(100, steps // 4)}", f"checkpoint_every={max(100, steps // 4)}"]


def _comparable(run_dir: Path) -> list[dict]:
    return [{k: v for k, v in r.items() if not k.startswith("time/")}
            for r in read_metrics(run_dir)]


def _sweep(backend_name: str, out: Path, args: argparse.Namespace) -> dict:
    trials = seed_trials("quickstart", _overrides(args.steps), range(args.trials), out)
    load = os.getloadavg()[0]
    t0 = time.perf_counter()
    start_s = None
    if backend_name == "local":
        backend = LocalBackend(jobs=args.jobs, poll_interval=0.5)
    else:
        backend = RayBackend(jobs=args.jobs, num_cpus=args.jobs, cpus_per_trial=1,
                             poll_interval=0.5)
        backend.connect()
        start_s = time.perf_counter() - t0
    results = run_trials(backend, trials, echo=None)  # leaving it stops Ray
    wall = time.perf_counter() - t0
    bad = [(r.trial.name, r.error) for r in results if r.state is not TrialState.DONE]
    if bad:
        raise SystemExit(f"{backend_name} sweep failed: {bad}")
    trial_walls = [r.wall_s for r in results]
    return {"backend": backend_name, "wall_s": round(wall, 2),
            "load_1min_before_after": [round(load, 2), round(os.getloadavg()[0], 2)],
            "ray_start_s": None if start_s is None else round(start_s, 2),
            "trial_wall_s": [round(w, 2) for w in trial_walls],
            # the sweep's time outside its trials: start-up, scheduling, syncing, shut-down
            "outside_trials_s": round(wall - sum(trial_walls) / args.jobs, 2)}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--trials", type=int, default=4)
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("--steps", type=int, default=250, help="env steps per trial (default 250)")
    p.add_argument("--repeats", type=int, default=2,
                   help="sweeps per backend, in ABBA order (default 2)")
    p.add_argument("--no-warmup", dest="warmup", action="store_false",
                   help="skip the untimed 1-trial warm-up sweep on each backend")
    p.add_argument("--first", choices=("local", "ray"), default="local",
                   help="which backend's sweep runs first (default local)")
    args = p.parse_args()
    rec = Recorder("sweep_overhead", packages=(*PACKAGES, "ray"))
    ab = ("local", "ray") if args.first == "local" else ("ray", "local")
    order = [b for i in range(args.repeats) for b in (ab if i % 2 == 0 else ab[::-1])]
    root = Path(tempfile.mkdtemp(prefix="sweep-overhead-"))
    runs, equal = [], True

    def write() -> None:
        """Results so far (after each sweep once both backends ran: a cut-short invocation
        still leaves its numbers, with ``complete`` false)."""
        mean = {b: sum(r["wall_s"] for r in runs if r["backend"] == b)
                / sum(r["backend"] == b for r in runs) for b in ("local", "ray")}
        frac = (mean["ray"] - mean["local"]) / mean["local"]
        starts = [r["ray_start_s"] for r in runs if r["ray_start_s"] is not None]
        outside = {b: sum(r["outside_trials_s"] for r in runs if r["backend"] == b)
                   / sum(r["backend"] == b for r in runs) for b in ("local", "ray")}
        fixed = (outside["ray"] - outside["local"]) / mean["local"]
        payload = {
            "complete": len(runs) == len(order),
            "trials": args.trials, "jobs": args.jobs, "steps_per_trial": args.steps,
            "warmup": args.warmup,
            "trial_overrides": _overrides(args.steps), "order": order, "runs": runs,
            "local_wall_s": round(mean["local"], 2), "ray_wall_s": round(mean["ray"], 2),
            "ray_start_s": round(sum(starts) / len(starts), 2),
            "outside_trials_s": {b: round(v, 2) for b, v in outside.items()},
            "ray_overhead_fraction": round(frac, 4), "goal": GOAL, "meets_goal": frac <= GOAL,
            # Ray's own cost, from the time outside trials (less load-sensitive than walls)
            "ray_fixed_overhead_fraction": round(fixed, 4),
            "metrics_equal_across_backends": equal,
        }
        body = [
            (f"{args.trials} quickstart trials of {args.steps} env steps, {args.jobs} at a time; "
             f"sweeps in the order {', '.join(order)}."),
            "",
            md_table(["backend", "sweep wall clock (s)", "Ray start (s)", "trial wall clock (s)",
                      "outside trials (s)"],
                     [(r["backend"], r["wall_s"], r["ray_start_s"] or "",
                       ", ".join(f"{w:.1f}" for w in r["trial_wall_s"]), r["outside_trials_s"])
                      for r in runs]),
            "",
            ("*outside trials* = sweep wall clock - sum of trial wall clocks / jobs: start-up, "
             "scheduling, syncing and shut-down, less sensitive to the machine's load than the "
             "wall clocks themselves (Ray trial wall clocks include the actor's start)."),
            "",
            (f"**ray_overhead_fraction = {frac:.3f}** (goal <= {GOAL}; mean local "
             f"{mean['local']:.1f} s, mean Ray {mean['ray']:.1f} s). Metrics equal across "
             f"backends: {equal}."),
            "",
            (f"ray_fixed_overhead_fraction = {fixed:.3f}: (Ray's mean time outside trials "
             f"{outside['ray']:.1f} s - the local pool's {outside['local']:.1f} s) / mean local "
             "wall clock."),
        ]
        rec.write(payload, body)
        print(f"ray_overhead_fraction {frac:.3f} (local {mean['local']:.1f} s, ray "
              f"{mean['ray']:.1f} s, Ray start {payload['ray_start_s']:.1f} s); fixed "
              f"{fixed:.3f}; metrics equal: {equal}")

    if args.warmup:  # untimed: file caches and Python bytecode warm for both backends
        warm = argparse.Namespace(**{**vars(args), "trials": 1, "steps": 100})
        for name in ("local", "ray"):
            _sweep(name, root / f"warmup-{name}", warm)
    try:
        for i, name in enumerate(order):
            out = root / f"{i}-{name}"
            runs.append(_sweep(name, out, args))
            print(f"{name}: {runs[-1]['wall_s']:.1f} s", flush=True)
            if i > 0:  # every sweep's metrics equal the first sweep's, seed by seed
                first = root / f"0-{order[0]}"
                equal &= all(_comparable(out / f"seed{s}") == _comparable(first / f"seed{s}")
                             for s in range(args.trials))
                write()
    finally:
        shutil.rmtree(root, ignore_errors=True)


if __name__ == "__main__":
    main()
