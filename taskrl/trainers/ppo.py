"""Flat PPO training loop (the thesis 001 §2.6 baselines: flat PPO and PPO with action repeat).

Each iteration collects ``rollout_length`` steps from ``n_envs`` envs (one batched action
selection per step), then runs the jitted epoch loop of
:meth:`taskrl.agents.ppo.agent.PPOAgent.update`. The envs are stepped by a
:class:`taskrl.rollout.sampler.SharedMemorySampler`: in this process (``sampler_workers=0``)
or by worker processes; both give the same trajectories. Checkpoints hold the envs
mid-episode (the same format for any worker count).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from taskrl.agents.ppo.agent import PPOAgent, PPOHyperparams
from taskrl.config import PPOConfig, section
from taskrl.errors import TaskRLError
from taskrl.rollout.episodes import EpisodePolicy, run_episodes
from taskrl.rollout.sampler import ActionRepeat, SharedMemorySampler
from taskrl.tasks.discrete import discrete_actions
from taskrl.tasks.registry import make_env
from taskrl.trainers.base import policy_rng, refuse_task
from taskrl.trainers.on_policy import OnPolicyTrainer, time_limit_fields

__all__ = ["ActionRepeat", "PPOTrainer"]


class PPOTrainer(OnPolicyTrainer):
    """Flat PPO (optionally with action repeat) behind the :class:`Trainer` protocol; worker
    processes, evaluation and checkpoints as in :class:`OnPolicyTrainer`."""

    def __init__(self, config: PPOConfig) -> None:
        self.config = cfg = config
        wrap = (lambda e: ActionRepeat(e, cfg.action_repeat)) if cfg.action_repeat > 1 else (
            lambda e: e)
        self.env_wrapper = wrap
        self.eval_env = wrap(make_env(cfg.env))
        space = self.eval_env.action_space
        if not isinstance(space, gym.spaces.Box):
            raise TaskRLError(f"PPO here needs a Box or Discrete action space, {cfg.env} has "
                              f"{space}")
        self.act_low, self.act_high = space.low, space.high
        obs_dim = int(np.prod(self.eval_env.observation_space.shape))
        self.agent = PPOAgent(obs_dim, space.shape[0], section(cfg, PPOHyperparams),
                              seed=cfg.seed, n_actions=discrete_actions(space))
        self.rng = np.random.default_rng(cfg.seed)
        # Env i starts from seed `seed * 10_000 + i` whatever the worker count.
        self.sampler = SharedMemorySampler(cfg.env, cfg.n_envs, n_workers=cfg.sampler_workers,
                                           seed=cfg.seed * 10_000, action_repeat=cfg.action_repeat)
        self.obs = self.sampler.reset()
        self.env_steps = 0
        self.loops = 0

    @property
    def envs(self) -> list[gym.Env]:
        """The training envs when they live in this process (``sampler_workers=0``), else []."""
        return self.sampler.envs

    def loop_size(self) -> tuple[int, bool, str]:
        """Env steps per loop, whether exact, and why (:func:`taskrl.run.budget_note`)."""
        cfg = self.config
        how = f"n_envs {cfg.n_envs} × rollout_length {cfg.rollout_length}" + (
            f" × action_repeat {cfg.action_repeat}" if cfg.action_repeat > 1 else "")
        return cfg.rollout_length * cfg.n_envs * cfg.action_repeat, True, how

    def train_loop(self) -> dict[str, float]:
        cfg = self.config
        T, N = cfg.rollout_length, cfg.n_envs
        keys = ("obs", "actions", "log_probs", "values", "rewards", "dones")
        buf: dict[str, list] = {k: [] for k in keys}
        finished: list[float] = []
        results = []
        for _ in range(T):
            actions, log_probs, values = self.agent.act(self.obs, self.rng)
            # An episode ends at a time limit too (done = 1); the agent bootstraps a
            # truncation from V(final_obs) (rollout keys `truncated`, `final_obs`).
            res = self.sampler.step(actions, self.act_low, self.act_high)
            finished.extend(res.finished)
            results.append(res)
            for k, v in zip(keys, (self.obs, actions, log_probs, values, res.rewards,
                                   res.dones), strict=True):
                buf[k].append(v)
            self.obs = res.obs
        rollout = {k: np.stack(v) for k, v in buf.items()}
        rollout.update(time_limit_fields(results))
        rollout["last_obs"] = self.obs
        metrics = self.agent.update(rollout)
        self.env_steps += T * N * cfg.action_repeat
        self.loops += 1
        if finished:
            metrics["train_return"] = float(np.mean(finished))
        metrics["batch_reward_mean"] = float(rollout["rewards"].mean())
        return metrics

    def evaluate_on(self, env: gym.Env, episodes: int, seed: int) -> list[float]:
        """Returns of ``episodes`` episodes of the deterministic (mean) policy on ``env``
        (reset with seeds ``seed, seed + 1, …``); ``env`` must match the training env's
        spaces; wrap it with ``self.env_wrapper`` first to get the training action repeat."""
        ep = run_episodes([env], self.acting_policy(), n_episodes=episodes,
                          seeds=range(seed, seed + episodes))
        return ep.returns.tolist()

    def acting_policy(self, deterministic: bool = True, rng: np.random.Generator | None = None,
                      task: Any = None) -> EpisodePolicy:
        """:meth:`taskrl.trainers.base.Trainer.acting_policy`: the mean μ(s), or a ~ π(·|s)."""
        refuse_task(task, "PPO")
        if deterministic:
            return lambda obs, first: self.agent.act_deterministic(obs)
        gen = policy_rng(rng)
        return lambda obs, first: self.agent.act(obs, gen)[0]
