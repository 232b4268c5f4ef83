"""Does the observation normaliser's update schedule explain PPO's Hopper gap to SB3 (issue 9)?

taskrl's PPO agent updates its running observation statistics once per rollout, after the
update, and normalises the stored raw observations with the statistics they were collected
with; SB3's ``VecNormalize`` updates them at every env step and stores observations normalised
with the statistics of their time. Variant ``step`` replays SB3's schedule on taskrl's learner
(:class:`StepNormPPO`: the agent's own normaliser off, a ``VecNormalize``-style running
mean / variance (count starting at 1e-4, ε 1e-8, clip ±10) in the trainer, updated with each
step's observations, terminal observations normalised after that update, evaluation with the
current statistics); variant ``rollout`` is the ``ppo-hopper`` preset as it ships. Same seeds,
500k env steps, deterministic evaluation over 5 episodes every ``--eval-every`` steps.

    python benchmarks/investigations/ppo_step_obsnorm.py --seeds 4 --jobs 2          # both variants, ~40 min
    python benchmarks/investigations/ppo_step_obsnorm.py --variants step --seeds 1 --steps 20000
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from _results import write_results


class RunningMeanStd:
    """SB3's ``RunningMeanStd`` (count from 1e-4; Chan et al.'s parallel merge)."""

    def __init__(self, dim: int) -> None:
        self.mean, self.var, self.count = np.zeros(dim), np.ones(dim), 1e-4

    def update(self, x: np.ndarray) -> None:
        x = np.asarray(x, np.float64).reshape(-1, self.mean.size)
        b_mean, b_var, n = x.mean(0), x.var(0), x.shape[0]
        delta, total = b_mean - self.mean, self.count + n
        self.mean = self.mean + delta * n / total
        m2 = self.var * self.count + b_var * n + delta**2 * self.count * n / total
        self.var, self.count = m2 / total, total

    def normalize(self, x: np.ndarray, clip: float = 10.0) -> np.ndarray:
        return np.clip((x - self.mean) / np.sqrt(self.var + 1e-8), -clip, clip).astype(
            np.float32)


def step_norm_trainer(cfg: Any) -> Any:
    """A :class:`~taskrl.trainers.ppo.PPOTrainer` whose observations are normalised per env
    step, as SB3's ``VecNormalize`` does (module docstring)."""
    from taskrl.rollout.episodes import run_episodes
    from taskrl.trainers.ppo import PPOTrainer

    class StepNormPPO(PPOTrainer):
        def __init__(self, config: Any) -> None:
            super().__init__(replace(config, normalize_obs=False))
            self.rms = RunningMeanStd(self.obs.shape[-1])
            self.rms.update(self.obs)

        def train_loop(self) -> dict[str, float]:
            T = self.config.rollout_length
            keys = ("obs", "actions", "log_probs", "values", "rewards", "dones")
            buf: dict[str, list] = {k: [] for k in keys}
            truncated, final_obs, finished = [], [], []
            for _ in range(T):
                obs = self.rms.normalize(self.obs)
                actions, log_probs, values = self.agent.act(obs, self.rng)
                res = self.sampler.step(actions, self.act_low, self.act_high)
                finished.extend(res.finished)
                self.rms.update(res.obs)
                truncated.append(res.truncated)
                final_obs.append(self.rms.normalize(res.final_obs))
                for k, v in zip(keys, (obs, actions, log_probs, values, res.rewards, res.dones),
                                strict=True):
                    buf[k].append(v)
                self.obs = res.obs
            rollout = {k: np.stack(v) for k, v in buf.items()}
            rollout["truncated"] = np.stack(truncated)
            rollout["final_obs"] = np.where(rollout["truncated"][..., None],
                                            np.stack(final_obs), 0.0).astype(np.float32)
            rollout["last_obs"] = self.rms.normalize(self.obs)
            metrics = self.agent.update(rollout)
            self.env_steps += T * self.config.n_envs
            self.loops += 1
            if finished:
                metrics["train_return"] = float(np.mean(finished))
            return metrics

        def evaluate_on(self, env: Any, episodes: int, seed: int) -> list[float]:
            ep = run_episodes(
                [env], lambda obs, first: self.agent.act_deterministic(self.rms.normalize(obs)),
                n_episodes=episodes, seeds=range(seed, seed + episodes))
            return ep.returns.tolist()

    return StepNormPPO(cfg)


def train_one(variant: str, seed: int, steps: int, eval_every: int) -> dict[str, Any]:
    """One run in this process: eval returns at every ``eval_every`` env steps and the end."""
    from taskrl.presets import get_preset
    from taskrl.rollout.episodes import EVAL_SEED
    from taskrl.trainers.ppo import PPOTrainer

    cfg = replace(get_preset("ppo-hopper"), seed=seed, total_steps=steps)
    trainer = step_norm_trainer(cfg) if variant == "step" else PPOTrainer(cfg)
    rows, t0, next_eval = [], time.time(), eval_every
    while trainer.env_steps < steps:
        trainer.train_loop()
        if trainer.env_steps >= next_eval or trainer.env_steps >= steps:
            next_eval += eval_every
            ret = float(np.mean(trainer.evaluate_on(trainer.eval_env, cfg.eval_episodes,
                                                    EVAL_SEED)))
            rows.append({"env_steps": trainer.env_steps, "eval_return": ret})
    trainer.close()
    return {"variant": variant, "seed": seed, "wall_s": round(time.time() - t0, 1),
            "final_eval_return": rows[-1]["eval_return"],
            "mean_over_checkpoints": float(np.mean([r["eval_return"] for r in rows])),
            "checkpoints": rows}


def summarise(runs: list[dict[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for v in sorted({r["variant"] for r in runs}):
        mine = [r for r in runs if r["variant"] == v]
        finals = [r["final_eval_return"] for r in mine]
        out[v] = {"seeds": [r["seed"] for r in mine], "finals": finals,
                  "final_mean": float(np.mean(finals)), "final_std": float(np.std(finals)),
                  "mean_over_checkpoints": float(np.mean([r["mean_over_checkpoints"]
                                                          for r in mine]))}
    return out


def markdown(res: dict[str, Any]) -> str:
    lines = [f"PPO on Hopper-v5, {res['steps']} env steps, `ppo-hopper` settings.", "",
             "| variant | seeds | final returns | final mean ± std | mean over checkpoints |",
             "|---|---|---|---|---|"]
    for v, s in res["summary"].items():
        lines.append(f"| {v} | {s['seeds']} | {', '.join(f'{x:.0f}' for x in s['finals'])} | "
                     f"{s['final_mean']:.0f} ± {s['final_std']:.0f} | "
                     f"{s['mean_over_checkpoints']:.0f} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--variants", default="step,rollout")
    p.add_argument("--seeds", type=int, default=4)
    p.add_argument("--steps", type=int, default=500_000)
    p.add_argument("--eval-every", type=int, default=20_480)
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("--name", default="ppo_step_obsnorm")
    p.add_argument("--one", nargs=2, default=None, help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.one:
        print(json.dumps(train_one(args.one[0], int(args.one[1]), args.steps, args.eval_every)))
        return 0
    jobs = [(v, s) for s in range(args.seeds) for v in args.variants.split(",")]

    def child(job: tuple[str, int]) -> dict[str, Any]:
        cmd = [sys.executable, __file__, "--one", job[0], str(job[1]), "--steps",
               str(args.steps), "--eval-every", str(args.eval_every)]
        out = subprocess.run(cmd, check=True, capture_output=True, text=True).stdout
        return json.loads(out.strip().splitlines()[-1])

    with ThreadPoolExecutor(args.jobs) as pool:
        runs = list(pool.map(child, jobs))
    res = {"steps": args.steps, "eval_every": args.eval_every, "runs": runs,
           "summary": summarise(runs)}
    write_results(args.name, res, markdown(res))
    print(markdown(res))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
