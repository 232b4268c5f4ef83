"""What do the final Hopper-v5 policies of a group of runs do? Episode length, fall and distance.

The V-MPO held-out seeds split into runs near PPO's return and runs stuck at a return of
≈ 200-250 from the first 100k env steps on (issue 31). This plays each run's newest checkpoint
with its deterministic policy (what the evaluations score; :func:`taskrl.load`) on
``--episodes`` episodes reset with seeds 10 000 000 + k (the evaluations' seeds) and reports per
run: the return, the episode length, whether the episode ended by falling (``terminated``, the
hopper left its healthy range) or at the 1000-step time limit, the distance travelled forward
(Δx of the torso), the per-step return, and the share of steps with each action dimension at
its bound (|a| ≥ 0.999, where the env clips). Writes ``benchmarks/results/<--name>.{json,md}``.

    python benchmarks/investigations/hopper_gaits.py RUN_DIR [RUN_DIR ...] --name NAME
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from _results import RESULTS_DIR, Recorder, md_table

from taskrl.rollout.episodes import EVAL_SEED  # evaluation episode k resets with EVAL_SEED + k

AT_BOUND = 0.999


def play_run(run_dir: Path, episodes: int) -> dict[str, Any]:
    """The run's newest checkpoint, deterministic policy, ``episodes`` evaluation episodes."""
    import taskrl

    policy = taskrl.load(run_dir)
    env = policy.make_env()
    out: dict[str, list[float]] = {k: [] for k in ("return", "steps", "fell", "dx")}
    saturation = []
    for k in range(episodes):
        obs, _ = env.reset(seed=EVAL_SEED + k)
        policy.reset()
        x0 = float(env.unwrapped.data.qpos[0])
        total, steps, actions, terminated = 0.0, 0, [], False
        while True:
            action = policy.act(obs)
            actions.append(np.asarray(action, np.float64))
            obs, reward, terminated, truncated, _ = env.step(action)
            total, steps = total + float(reward), steps + 1
            if terminated or truncated:
                break
        out["return"].append(total)
        out["steps"].append(steps)
        out["fell"].append(float(terminated))
        out["dx"].append(float(env.unwrapped.data.qpos[0]) - x0)
        saturation.append((np.abs(np.array(actions)) >= AT_BOUND).mean(axis=0))
    env.close()
    res: dict[str, Any] = {"run_dir": str(run_dir)}
    res.update({k: float(np.mean(v)) for k, v in out.items()})
    res["return_per_step"] = res["return"] / res["steps"]
    res["share_at_action_bound"] = np.mean(saturation, axis=0).tolist()
    return res


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("run_dirs", nargs="+", type=Path)
    p.add_argument("--episodes", type=int, default=3)
    p.add_argument("--name", default="hopper_gaits")
    p.add_argument("--out-dir", default=None, help="results dir (default benchmarks/results)")
    args = p.parse_args(argv)
    rec = Recorder(args.name, Path(args.out_dir) if args.out_dir else RESULTS_DIR, argv)
    runs = [play_run(d, args.episodes) for d in args.run_dirs]
    rows = [["/".join(Path(r["run_dir"]).parts[-2:]),
             f"{r['return']:.0f}", f"{r['steps']:.0f}", f"{r['fell']:.2f}", f"{r['dx']:.2f}",
             f"{r['return_per_step']:.2f}",
             " / ".join(f"{s:.2f}" for s in r["share_at_action_bound"])] for r in runs]
    lines = [(f"Newest checkpoint of each run, deterministic policy, {args.episodes} episodes "
              f"(reset seeds {EVAL_SEED} + k), means over the episodes."), "",
             md_table(["run", "return", "episode steps", "fell", "forward Δx (m)",
                       "return per step", "share of steps at the action bound (per dim)"], rows)]
    rec.write({"episodes": args.episodes, "runs": runs}, lines)
    print("\n".join(lines))


if __name__ == "__main__":
    main()
