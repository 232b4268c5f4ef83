"""HER on Fetch Reach: taskrl against Stable-Baselines3's SAC + ``HerReplayBuffer`` (issue 12
item 5), side by side in one run.

Both learn FetchReach-v4's sparse task (r = −1[‖grip − goal‖ > 0.05], 50-step episodes): SB3 on
gymnasium-robotics' ``FetchReach-v4`` itself, taskrl on the ``FetchReachGoal`` family (the same
robot env step for step, tested in tests/tasks/test_mujoco_families.py, with the goal as the task
z). Same settings on both sides (docs/originals.md's Fetch column of "SAC settings used", except the
learning rate and the update ratio):

* SAC, 256-256 nets, batch 256, γ 0.98, lr 1e-3, τ 5e-3, automatic entropy tuning with target −|A|;
* 250 gradient steps every 250 env steps (1 per env step, SB3's default ratio), updates from 1000
  env steps on. With the original lr 3e-3 and 100 updates per 250 steps, taskrl's HER reached
  0–4 % success in 8000 env steps (1 seed; with lr 1e-3 and 1 update per step: 72 % at 4000,
  100 % at 6000), too slow for a side-by-side run here;
* HER "future" with 4 sampled goals: SB3 relabels 4/5 of each minibatch at sampling time
  (``n_sampled_goal=4``, future goals inclusive of the current step); taskrl stores each
  trajectory once with its goal and 4 times with per-step future goals k ~ U{t..T−1}
  (``n_relabels=4``; the same 4/5 relabeled share of the replay in expectation).

Differences we keep: SB3 acts uniformly at random for its first ``learning_starts`` steps, taskrl
with its (untrained) policy; SB3's policy sees [achieved_goal, desired_goal, observation]
(16 inputs), taskrl's [observation, goal] (13; achieved_goal = observation[:3]).

Evaluation (the same function for both): the deterministic policy on the 25 fixed goals of
``FetchReachGoal.eval_tasks()``; success = FetchReach's ``is_success`` at the last step. Train
wall-clock excludes evaluation and includes JAX compilation. Runs one library at a time
(seed-interleaved) so they never share the cores. Wall-clock ratios need a quiet machine: under a
load of ~10 on the 2 cores, SB3's torch (2 threads) took ~0.4 s per gradient step here, against
~15 ms in the quiet parity runs (benchmarks/results/parity.md).

JSON: per library the curves (success vs env steps and vs train wall-clock, mean and std over
seeds), final success, train wall-clock; ``success_ratio_vs_sb3`` (taskrl's final mean success ÷
SB3's) and ``wallclock_ratio_vs_sb3`` (taskrl's mean train wall-clock ÷ SB3's). The issue's goal:
the same success at equal env steps in at most half SB3's wall-clock. PNG: both curves.

    python benchmarks/her_vs_sb3.py            # 3 seeds x 10k env steps (~20 min on 2 idle cores)
    python benchmarks/her_vs_sb3.py --quick    # 1 seed x 1500 env steps: checks the script runs
"""

from __future__ import annotations

import argparse
import contextlib
import io
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from _results import RESULTS_DIR, Recorder, md_table

HIDDEN = (256, 256)
SETTINGS = {"batch_size": 256, "gamma": 0.98, "lr": 1e-3, "tau": 5e-3, "steps_per_loop": 250,
            "updates_per_loop": 250, "warmup_steps": 1000, "n_sampled_goal": 4}
EVAL_SEED = 10_000_000

ActFn = Callable[[np.ndarray, np.ndarray], np.ndarray]


def evaluate(act: ActFn, goals: np.ndarray, envs: list[Any]) -> float:
    """Final-step success rate of ``act(obs (n, 10), goals (n, 3)) -> actions`` on ``goals``."""
    from taskrl.tasks.fetch import FetchReachGoal

    obs = np.stack([env.reset(seed=EVAL_SEED + i, options={"task": g})[0]
                    for i, (env, g) in enumerate(zip(envs, goals, strict=True))])
    for _ in range(envs[0].horizon):
        actions = np.asarray(act(obs, goals), np.float32)
        obs = np.stack([env.step(a)[0] for env, a in zip(envs, actions, strict=True)])
    return float(np.mean(FetchReachGoal.success(obs, goals)))


def _progress(lib: str, seed: int, curve: dict[str, list[float]]) -> None:
    print(f"  {lib} seed {seed}: {curve['env_steps'][-1]} env steps, success "
          f"{curve['success'][-1]:.2f}, train {curve['wall_s'][-1]:.0f} s", file=sys.stderr,
          flush=True)


def run_taskrl(seed: int, total: int, eval_every: int, goals: np.ndarray,
               envs: list[Any]) -> dict[str, list[float]]:
    from taskrl.config import GHConfig
    from taskrl.trainers.hindsight import HindsightTrainer

    s = SETTINGS
    cfg = GHConfig(env="FetchReachGoal", agent="sac", relabeler="her", seed=seed, hidden=HIDDEN,
                   batch_size=s["batch_size"], gamma=s["gamma"], lr=s["lr"], tau=s["tau"],
                   steps_per_loop=s["steps_per_loop"], updates_per_loop=s["updates_per_loop"],
                   warmup_steps=s["warmup_steps"], n_relabels=s["n_sampled_goal"],
                   replay_size=(1 + s["n_sampled_goal"]) * total, total_steps=total).validate()
    tr = HindsightTrainer(cfg)

    def act(obs: np.ndarray, g: np.ndarray) -> np.ndarray:
        return tr.agent.act(obs, g, None, True)

    curve: dict[str, list[float]] = {"env_steps": [0], "wall_s": [0.0],
                                     "success": [evaluate(act, goals, envs)]}
    train_s = 0.0
    while tr.env_steps < total:
        t0 = time.perf_counter()
        tr.train_loop()
        train_s += time.perf_counter() - t0
        if tr.env_steps % eval_every == 0 or tr.env_steps >= total:
            curve["env_steps"].append(tr.env_steps)
            curve["wall_s"].append(train_s)
            curve["success"].append(evaluate(act, goals, envs))
            _progress("taskrl", seed, curve)
    return curve


def run_sb3(seed: int, total: int, eval_every: int, goals: np.ndarray,
            envs: list[Any]) -> dict[str, list[float]]:
    import gymnasium as gym
    from stable_baselines3 import SAC, HerReplayBuffer
    from stable_baselines3.common.callbacks import BaseCallback

    with contextlib.redirect_stderr(io.StringIO()):  # gymnasium-robotics' import notice
        import gymnasium_robotics
    gym.register_envs(gymnasium_robotics)
    s = SETTINGS
    model = SAC(
        "MultiInputPolicy", gym.make("FetchReach-v4"), learning_rate=s["lr"],
        buffer_size=total, learning_starts=s["warmup_steps"] - 1, batch_size=s["batch_size"],
        tau=s["tau"], gamma=s["gamma"], train_freq=(s["steps_per_loop"], "step"),
        gradient_steps=s["updates_per_loop"], ent_coef="auto", replay_buffer_class=HerReplayBuffer,
        replay_buffer_kwargs={"n_sampled_goal": s["n_sampled_goal"],
                              "goal_selection_strategy": "future"},
        policy_kwargs={"net_arch": list(HIDDEN)}, seed=seed, verbose=0, device="cpu")

    def act(obs: np.ndarray, g: np.ndarray) -> np.ndarray:
        return model.predict({"observation": obs, "achieved_goal": obs[:, :3],
                              "desired_goal": g}, deterministic=True)[0]

    curve: dict[str, list[float]] = {"env_steps": [0], "wall_s": [0.0],
                                     "success": [evaluate(act, goals, envs)]}

    class Evaluate(BaseCallback):
        def _on_training_start(self) -> None:
            self.start, self.eval_s = time.perf_counter(), 0.0

        def _on_step(self) -> bool:
            if self.num_timesteps % eval_every == 0 or self.num_timesteps >= total:
                t0 = time.perf_counter()
                wall = t0 - self.start - self.eval_s
                curve["env_steps"].append(self.num_timesteps)
                curve["wall_s"].append(wall)
                curve["success"].append(evaluate(act, goals, envs))
                _progress("sb3", seed, curve)
                self.eval_s += time.perf_counter() - t0
            return True

    model.learn(total_timesteps=total, callback=Evaluate())
    return curve


def _stack(curves: list[dict[str, list[float]]], key: str) -> np.ndarray:
    n = min(len(c[key]) for c in curves)
    return np.array([c[key][:n] for c in curves], float)


def summarise(curves: dict[str, list[dict[str, list[float]]]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for lib, runs in curves.items():
        success, wall = _stack(runs, "success"), _stack(runs, "wall_s")
        out[lib] = {
            "env_steps": _stack(runs, "env_steps")[0].tolist(),
            "success_mean": success.mean(0).tolist(), "success_std": success.std(0).tolist(),
            "wall_s_mean": wall.mean(0).tolist(),
            "final_success_mean": float(success[:, -1].mean()),
            "final_success_std": float(success[:, -1].std()),
            "train_wall_clock_s_mean": float(wall[:, -1].mean()),
            "train_wall_clock_s_std": float(wall[:, -1].std()),
            "per_seed": runs,
        }
    t, s = out["taskrl"], out["sb3"]
    out["success_ratio_vs_sb3"] = (t["final_success_mean"] / s["final_success_mean"]
                                   if s["final_success_mean"] > 0 else None)
    out["wallclock_ratio_vs_sb3"] = t["train_wall_clock_s_mean"] / s["train_wall_clock_s_mean"]
    return out


def plot(res: dict[str, Any], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    for lib in ("taskrl", "sb3"):
        r = res[lib]
        mean, std = np.array(r["success_mean"]), np.array(r["success_std"])
        for ax, x in zip(axes, (r["env_steps"], r["wall_s_mean"]), strict=True):
            ax.plot(x, mean, label=f"{lib} (n={len(r['per_seed'])})")
            ax.fill_between(x, mean - std, mean + std, alpha=0.2)
    axes[0].set_xlabel("env steps")
    axes[1].set_xlabel("train wall-clock (s)")
    for ax in axes:
        ax.set_ylabel("success rate (25 fixed goals)")
        ax.set_ylim(-0.05, 1.05)
        ax.legend()
    fig.suptitle("FetchReach-v4, SAC + HER future (4 goals): taskrl vs Stable-Baselines3")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)


def markdown(res: dict[str, Any]) -> str:
    rows = [(lib, f"{res[lib]['final_success_mean']:.2f} ± {res[lib]['final_success_std']:.2f}",
             f"{res[lib]['train_wall_clock_s_mean']:.0f} ± {res[lib]['train_wall_clock_s_std']:.0f}")
            for lib in ("taskrl", "sb3")]
    ratio = res["success_ratio_vs_sb3"]
    lines = [
        (f"{res['seeds']} seeds × {res['total_steps']} env steps"
        f"{' (quick smoke test: not a result)' if res['quick'] else ''}; torch threads "
        f"{res['torch_threads']}."),
        "",
        md_table(("library", "final success (mean ± std)", "train wall-clock s (mean ± std)"),
                 rows),
        "",
        (f"success_ratio_vs_sb3 = {'—' if ratio is None else f'{ratio:.2f}'}, "
        f"wallclock_ratio_vs_sb3 = {res['wallclock_ratio_vs_sb3']:.2f} (goal: same success in "
        "at most 0.5)."),
    ]
    return "\n".join(lines) + "\n"


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--seeds", type=int, default=3)
    p.add_argument("--steps", type=int, default=10_000)
    p.add_argument("--eval-every", type=int, default=1000)
    p.add_argument("--torch-threads", type=int, default=None,
                   help="torch threads of SB3 (default: torch's own, the cores)")
    p.add_argument("--quick", action="store_true")
    args = p.parse_args()
    name = "her_vs_sb3_quick" if args.quick else "her_vs_sb3"
    rec = Recorder(name)
    seeds, total, every = (1, 1500, 500) if args.quick else (args.seeds, args.steps,
                                                             args.eval_every)
    if every % SETTINGS["steps_per_loop"] or total % every:
        raise SystemExit("--eval-every must be a multiple of 250 and divide --steps")
    import torch

    from taskrl.tasks import make_family

    if args.torch_threads:
        torch.set_num_threads(args.torch_threads)

    family = make_family("FetchReachGoal")
    goals = family.eval_tasks()
    envs = [make_family("FetchReachGoal") for _ in goals]
    curves: dict[str, list[dict[str, list[float]]]] = {"taskrl": [], "sb3": []}
    for seed in range(seeds):
        for lib, fn in (("taskrl", run_taskrl), ("sb3", run_sb3)):
            t0 = time.time()
            curves[lib].append(fn(seed, total, every, goals, envs))
            print(f"{lib} seed {seed}: success {curves[lib][-1]['success'][-1]:.2f}, train "
                  f"{curves[lib][-1]['wall_s'][-1]:.0f} s ({time.time() - t0:.0f} s with eval)",
                  file=sys.stderr)
    res = {"seeds": seeds, "total_steps": total, "eval_every": every, "quick": args.quick,
           "settings": {**SETTINGS, "hidden": list(HIDDEN)},
           "torch_threads": torch.get_num_threads(), **summarise(curves)}
    rec.write(res, markdown(res))
    plot(res, RESULTS_DIR / name / "success.png")
    print(markdown(res))


if __name__ == "__main__":
    main()
