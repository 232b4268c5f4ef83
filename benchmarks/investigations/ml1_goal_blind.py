"""How much of ML1 reach's success needs the hidden goal? A goal-blind scripted baseline.

Thesis 003's comparison (issue 36) asks whether a demonstration lets the agent find a goal that a
rewards-only agent must search for. On ML1 ``reach-v3`` that only shows if success needs the goal.
This plays Meta-World's scripted ``SawyerReachV3Policy`` on every test goal of ``metaworld.ML1``
(``--benchmark-seed``, the goals the benchmark's evaluation uses), one trial each
(``max_path_length`` env steps, success = ``info["success"]`` at any step, as a trial counts it):

- ``oracle``: the policy sees the true goal (obs[36:39]): what a policy that knows the goal does;
- ``goal_blind``: the policy is shown the *mean train goal* instead, the best fixed target a
  policy that never infers the goal can aim at;

and ``share_within_success_radius_of_mean``: the fraction of test goals within Meta-World's 0.05
success radius of the mean train goal. Writes ``benchmarks/results/<--name>.{json,md}``.

    python benchmarks/investigations/ml1_goal_blind.py
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from _results import RESULTS_DIR, md_table, write_results

from taskrl.tasks.metaworld.benchmark import goal_observable_task, load_benchmark
from taskrl.tasks.metaworld.demos import scripted_policy

SUCCESS_RADIUS = 0.05
"""Meta-World v3 reach: success when the hand is within 0.05 of the goal."""
GOAL = slice(36, 39)


def goals(bench, split: str, cls: str) -> np.ndarray:
    env = bench.env_classes[cls]()
    out = []
    for task in bench.tasks[split][cls]:
        env.set_task(goal_observable_task(task))
        env.reset()
        out.append(np.array(env._get_pos_goal(), np.float64))
    env.close()
    return np.array(out)


def play(bench, cls: str, target: np.ndarray | None) -> list[bool]:
    """One trial per test goal; the scripted policy aims at ``target`` (None: the true goal)."""
    env = bench.env_classes[cls]()
    wins = []
    for task in bench.tasks["test"][cls]:
        env.set_task(goal_observable_task(task))
        obs, _ = env.reset()
        policy = scripted_policy(cls)
        success = False
        for _ in range(env.max_path_length):
            shown = np.array(obs, np.float64)
            if target is not None:
                shown[GOAL] = target
            obs, _, terminated, truncated, info = env.step(policy.get_action(shown))
            success = success or bool(info["success"])
            if success or terminated or truncated:
                break
        wins.append(success)
    env.close()
    return wins


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--task", default="reach-v3")
    p.add_argument("--benchmark-seed", type=int, default=0)
    p.add_argument("--name", default="ml1_reach_goal_blind")
    p.add_argument("--out-dir", type=Path, default=RESULTS_DIR)
    args = p.parse_args(argv)
    t0 = time.time()
    bench = load_benchmark("ML1", args.benchmark_seed, args.task)
    train, test = goals(bench, "train", args.task), goals(bench, "test", args.task)
    mean_goal = train.mean(axis=0)
    oracle, blind = play(bench, args.task, None), play(bench, args.task, mean_goal)
    res = {
        "task": args.task, "benchmark_seed": args.benchmark_seed, "test_goals": len(test),
        "mean_train_goal": mean_goal.tolist(), "test_goal_std": test.std(axis=0).tolist(),
        "share_within_success_radius_of_mean": float(np.mean(
            np.linalg.norm(test - mean_goal, axis=1) < SUCCESS_RADIUS)),
        "oracle_success": float(np.mean(oracle)), "goal_blind_success": float(np.mean(blind)),
        "wall_clock_s": round(time.time() - t0, 1),
    }
    rows = [["scripted policy, true goal", f"{res['oracle_success']:.2f}"],
            ["scripted policy aimed at the mean train goal (goal-blind)",
             f"{res['goal_blind_success']:.2f}"],
            ["test goals within 0.05 of the mean train goal",
             f"{res['share_within_success_radius_of_mean']:.2f}"]]
    md = (f"ML1 {args.task}, the {len(test)} test goals of benchmark seed {args.benchmark_seed}, "
          "one trial each; test-goal std per axis "
          + " / ".join(f"{s:.3f}" for s in res["test_goal_std"]) + ".\n\n"
          + md_table(["policy", "trial success on the test goals"], rows))
    write_results(args.name, res, md, out_dir=args.out_dir)
    print(md)


if __name__ == "__main__":
    main()
