"""The final checkpoints of an ``ml1_instructions.py`` run root, measured again with today's code.

Until commit 89a883f the ML1 instruction env played a *test*-split demonstration on the train
goal of the same index (ML1's one class is in both splits, and the demonstration took the first
split holding it), so every demonstrations run's test-goal evaluation, goal probe and path
analysis on ML1 showed the agent another goal's demonstration. Training (train split) was not
affected, nor ML10 / ML45 (their test classes are not train classes). This replays, per run:

- ``test_success``: the run's own evaluation of its final checkpoint (``taskrl eval
  --stochastic``: the same episodes and action noise as the run's last evaluation, now with the
  trials' own demonstrations), and ``train_success`` beside it;
- ``goal_probe``: the probe of :mod:`taskrl.analysis.goal_probe` on the test goals;
- ``goal_paths``: the paths of :mod:`taskrl.analysis.goal_paths` on the test and the train
  goals, sampled actions.

    python benchmarks/investigations/ml1_final_checkpoints.py --root /work/runs/ml1_obsnorm \\
        --modes demo --name ml1_reach_obsnorm_500k_demo_rechecked
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from _results import RESULTS_DIR, md_table, write_results
from ml1_instructions import paths_arm, probe_arm

from taskrl.report.stats import mean_ci


def evaluate(run_dir: Path) -> dict[str, float]:
    """The run's own evaluation of its final checkpoint (stochastic, as the run played it)."""
    from taskrl.run import Run

    run = Run.open(run_dir, eval_deterministic=False)
    try:
        result = run.trainer.evaluate()
    finally:
        run.close()
    return {"env_steps": int(run.trainer.env_steps),
            "test_success": float(result["test/success"]),
            "train_success": float(result["train/success"]),
            "test_success_per_trial": [float(result[f"test/success/trial_{k}"])
                                       for k in range(3) if f"test/success/trial_{k}" in result]}


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--root", type=Path, required=True)
    p.add_argument("--modes", default="demo")
    p.add_argument("--episodes", type=int, default=30,
                   help="episodes of the probe and of each split's path analysis per run")
    p.add_argument("--name", required=True)
    p.add_argument("--out-dir", type=Path, default=RESULTS_DIR)
    args = p.parse_args(argv)
    t0 = time.time()
    arms: dict[str, Any] = {}
    rows = []
    for mode in args.modes.split(","):
        dirs = sorted((args.root / mode).glob("seed*"))
        if not dirs:
            raise SystemExit(f"ml1_final_checkpoints: no runs under {args.root / mode}")
        evals = [evaluate(d) for d in dirs]
        test = [e["test_success"] for e in evals]
        m, lo, hi = mean_ci(test)
        arm = {"seeds": len(dirs), "evaluations": evals,
               "final_test_success": {"mean": m, "ci95": [lo, hi], "per_seed": test},
               "final_train_success_mean": float(np.mean([e["train_success"] for e in evals])),
               "goal_probe": probe_arm(dirs, args.episodes),
               "goal_paths": {s: paths_arm(dirs, args.episodes, s) for s in ("test", "train")}}
        arms[mode] = arm
        print(f"[{time.time() - t0:.0f} s] {mode} done", flush=True)
        paths = arm["goal_paths"]
        rows.append([mode, len(dirs), f"{m:.2f} [{lo:.2f}, {hi:.2f}]",
                     f"{arm['final_train_success_mean']:.2f}",
                     f"{arm['goal_probe']['r2_mean'][0]:.2f}",
                     *(f"{paths[s]['mean'][0]['hit_own']:.2f} / {paths[s]['mean'][0]['hit_other']:.2f}"
                       for s in ("test", "train"))])
    res = {"root": str(args.root), "episodes": args.episodes, "arms": arms,
           "wall_clock_s": round(time.time() - t0, 1)}
    md = (f"Final checkpoints under `{args.root}`, measured again: the runs' own last evaluation "
          f"(stochastic), the goal probe and the paths ({args.episodes} episodes each).\n\n"
          + md_table(["arm", "seeds", "test-goal success", "train-goal success",
                      "goal R² at trial 0 (test)", "trial 0 hits own / other (test goals)",
                      "trial 0 hits own / other (train goals)"], rows))
    write_results(args.name, res, md, out_dir=args.out_dir)
    print(md)


if __name__ == "__main__":
    main()
