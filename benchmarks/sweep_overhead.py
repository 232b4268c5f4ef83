"""Sweep overhead of the Ray backend (issue 13 item 5): the same 4-trial sweep on the local
process pool and on a local Ray, side by side in one invocation.

    python benchmarks/sweep_overhead.py [--trials 4] [--jobs 2] [--steps 800] [--repeats 2]

Each sweep is ``--trials`` quickstart runs (seeds 0..trials-1, small nets, ``--steps`` env
steps), ``--jobs`` at a time. The Ray sweep's wall clock includes starting and stopping Ray
(``ray.init`` with ``--jobs`` CPUs, no dashboard), one actor per trial and the file sync that
brings every run dir home. Sweeps run in ABBA order (local, ray, ray, local for
``--repeats 2``) so a drift in the machine's load hits both alike. Reports

    ray_overhead_fraction = (mean Ray wall clock - mean local wall clock) / mean local wall clock

(goal <= 0.10), and checks that each seed's metrics are the same under both backends.
Writes ``benchmarks/results/sweep_overhead.json`` and ``.md``.
"""

from __future__ import annotations

import argparse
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
    return {"backend": backend_name, "wall_s": round(wall, 2),
            "ray_start_s": None if start_s is None else round(start_s, 2),
            "trial_wall_s": [round(r.wall_s, 2) for r in results]}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--trials", type=int, default=4)
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("--steps", type=int, default=800, help="env steps per trial (default 800)")
    p.add_argument("--repeats", type=int, default=2,
                   help="sweeps per backend, in ABBA order (default 2)")
    args = p.parse_args()
    rec = Recorder("sweep_overhead", packages=(*PACKAGES, "ray"))
    order = [b for i in range(args.repeats)
             for b in (("local", "ray") if i % 2 == 0 else ("ray", "local"))]
    root = Path(tempfile.mkdtemp(prefix="sweep-overhead-"))
    runs, equal = [], True
    try:
        for i, name in enumerate(order):
            out = root / f"{i}-{name}"
            runs.append(_sweep(name, out, args))
            print(f"{name}: {runs[-1]['wall_s']:.1f} s", flush=True)
            if i > 0:  # every sweep's metrics equal the first sweep's, seed by seed
                first = root / f"0-{order[0]}"
                equal &= all(_comparable(out / f"seed{s}") == _comparable(first / f"seed{s}")
                             for s in range(args.trials))
    finally:
        shutil.rmtree(root, ignore_errors=True)
    mean = {b: sum(r["wall_s"] for r in runs if r["backend"] == b)
            / sum(r["backend"] == b for r in runs) for b in ("local", "ray")}
    frac = (mean["ray"] - mean["local"]) / mean["local"]
    starts = [r["ray_start_s"] for r in runs if r["ray_start_s"] is not None]
    payload = {
        "trials": args.trials, "jobs": args.jobs, "steps_per_trial": args.steps,
        "trial_overrides": _overrides(args.steps), "order": order, "runs": runs,
        "local_wall_s": round(mean["local"], 2), "ray_wall_s": round(mean["ray"], 2),
        "ray_start_s": round(sum(starts) / len(starts), 2),
        "ray_overhead_fraction": round(frac, 4), "goal": GOAL, "meets_goal": frac <= GOAL,
        "metrics_equal_across_backends": equal,
    }
    body = [
        (f"{args.trials} quickstart trials of {args.steps} env steps, {args.jobs} at a time; "
         f"sweeps in the order {', '.join(order)}."),
        "",
        md_table(["backend", "sweep wall clock (s)", "Ray start (s)", "trial wall clock (s)"],
                 [(r["backend"], r["wall_s"], r["ray_start_s"] or "",
                   ", ".join(f"{w:.1f}" for w in r["trial_wall_s"])) for r in runs]),
        "",
        (f"**ray_overhead_fraction = {frac:.3f}** (goal <= {GOAL}; mean local "
         f"{mean['local']:.1f} s, mean Ray {mean['ray']:.1f} s). Metrics equal across "
         f"backends: {equal}."),
    ]
    rec.write(payload, body)
    print(f"ray_overhead_fraction {frac:.3f} (local {mean['local']:.1f} s, ray "
          f"{mean['ray']:.1f} s, Ray start {payload['ray_start_s']:.1f} s); metrics equal: "
          f"{equal}")


if __name__ == "__main__":
    main()
