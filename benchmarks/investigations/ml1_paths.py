"""Do the ML1 arms' agents head for the hidden goal, or sweep? Their paths against other goals.

Issue 36 asks why demonstrations do not reach 2× the rewards-only arm's test-goal success on
ML1 reach-v3. The goal probe (``goal_probe`` in ``ml1_instructions*.json``) finds no goal in
any arm's memory at a trial's start, yet every arm succeeds on about half of the test goals,
far above a scripted policy aimed at the mean goal (0.08, ``ml1_goal_blind.py``). This plays
each run's final checkpoint on the test goals (:mod:`taskrl.analysis.goal_paths`) and scores
each trial's path against its own goal and against the other episodes' goals: equal hit rates
mean the successes come from covering the goal region, not from knowing the goal. Both the
sampled actions (what the runs' evaluation plays) and the policy's mean are scored.

    python benchmarks/investigations/ml1_paths.py --root /work/runs/ml1_obsnorm \\
        --name ml1_reach_paths
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from _results import RESULTS_DIR, md_table, write_results
from ml1_instructions import paths_arm

MODES = ("demo", "language", "rewards")

def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--root", type=Path, required=True,
                   help="the ml1_instructions.py run root: <root>/<mode>/seed<k>")
    p.add_argument("--modes", default=",".join(MODES))
    p.add_argument("--episodes", type=int, default=30)
    p.add_argument("--name", default="ml1_reach_paths")
    p.add_argument("--out-dir", type=Path, default=RESULTS_DIR)
    args = p.parse_args(argv)
    t0 = time.time()
    arms: dict[str, Any] = {}
    for mode in args.modes.split(","):
        dirs = sorted((args.root / mode).glob("seed*"))
        if not dirs:
            raise SystemExit(f"ml1_paths: no runs under {args.root / mode}")
        arms[mode] = {policy: paths_arm(dirs, args.episodes, deterministic=policy == "mean")
                      for policy in ("sampled", "mean")}
        print(f"[{time.time() - t0:.0f} s] {mode} done", flush=True)
    res = {"root": str(args.root), "episodes": args.episodes, "arms": arms,
           "wall_clock_s": round(time.time() - t0, 1)}
    rows = []
    for mode, by_policy in arms.items():
        for policy, arm in by_policy.items():
            for t, r in enumerate(arm["mean"]):
                rows.append([mode, policy, t, f"{r['success']:.2f}", f"{r['hit_own']:.2f}",
                             f"{r['hit_other']:.2f}",
                             f"{r['min_dist_own']:.3f} / {r['min_dist_other']:.3f}",
                             f"{r['final_dist_own']:.3f} / {r['final_dist_other']:.3f}",
                             f"{r['path_length']:.2f}"])
    md = (f"Final checkpoints under `{args.root}`, {args.episodes} test-goal episodes per run, "
          "mean over seeds; each trial's TCP path against its own goal and against every other "
          "episode's goal (radius 0.05).\n\n"
          + md_table(["arm", "actions", "trial", "success", "hit own goal", "hit other goals",
                      "closest own / other", "final distance own / other", "path length (m)"],
                     rows))
    write_results(args.name, res, md, out_dir=args.out_dir)
    print(md)


if __name__ == "__main__":
    main()
