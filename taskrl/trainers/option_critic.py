"""Option-Critic training loop (Bacon et al. 2017; thesis 001 §2.6 compares HiPPO with it,
Fig 2.5 / 2.6).

Each iteration collects ``rollout_length`` steps of ``n_envs`` envs with one batched
:meth:`~taskrl.agents.option_critic.agent.OptionCriticAgent.act` per step, then one jitted
update. The envs are stepped by the :class:`~taskrl.rollout.sampler.SharedMemorySampler` (in
this process or by workers: the same trajectories). Checkpoints hold the envs mid-episode, the
option in force in each env and whether its next step starts an episode, so a resumed run
continues exactly.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from taskrl.agents.option_critic.agent import OptionCriticAgent
from taskrl.agents.option_critic.hyperparams import OptionCriticHyperparams
from taskrl.config import OptionCriticConfig, section
from taskrl.errors import TaskRLError
from taskrl.rollout.episodes import EpisodePolicy, run_episodes
from taskrl.rollout.sampler import SharedMemorySampler
from taskrl.tasks.registry import make_env
from taskrl.trainers.base import policy_rng, refuse_task
from taskrl.trainers.on_policy import OnPolicyTrainer, time_limit_fields


class OptionCriticTrainer(OnPolicyTrainer):
    """Option-Critic behind the :class:`Trainer` protocol (module docstring)."""

    def __init__(self, config: OptionCriticConfig) -> None:
        self.config = cfg = config
        self.eval_env = make_env(cfg.env)
        space = self.eval_env.action_space
        if not isinstance(space, gym.spaces.Box):
            raise TaskRLError(f"Option-Critic here needs a Box action space, {cfg.env} has "
                              f"{space}")
        self.act_low, self.act_high = space.low, space.high
        obs_dim = int(np.prod(self.eval_env.observation_space.shape))
        self.agent = OptionCriticAgent(obs_dim, space.shape[0],
                                       section(cfg, OptionCriticHyperparams), seed=cfg.seed)
        self.rng = np.random.default_rng(cfg.seed)
        self.sampler = SharedMemorySampler(cfg.env, cfg.n_envs, n_workers=cfg.sampler_workers,
                                           seed=cfg.seed * 10_000)
        self.obs = self.sampler.reset()
        self.option = np.zeros(cfg.n_envs, np.int32)
        self.first = np.ones(cfg.n_envs, bool)
        self.env_steps = 0
        self.loops = 0

    def loop_size(self) -> tuple[int, bool, str]:
        """Env steps per loop, whether exact, and why (:func:`taskrl.run.budget_note`)."""
        cfg = self.config
        return (cfg.rollout_length * cfg.n_envs, True,
                f"n_envs {cfg.n_envs} × rollout_length {cfg.rollout_length}")

    def train_loop(self) -> dict[str, float]:
        cfg = self.config
        keys = ("obs", "options", "actions", "rewards", "dones")
        buf: dict[str, list] = {k: [] for k in keys}
        finished: list[float] = []
        results = []
        switches = 0
        for _ in range(cfg.rollout_length):
            option, actions, terminated = self.agent.act(self.obs, self.option, self.first,
                                                         self.rng)
            switches += int((terminated & ~self.first).sum())
            res = self.sampler.step(actions, self.act_low, self.act_high)
            finished.extend(res.finished)
            results.append(res)
            for k, v in zip(keys, (self.obs, option, actions, res.rewards, res.dones),
                            strict=True):
                buf[k].append(v)
            self.obs, self.option, self.first = res.obs, option, res.dones > 0
        rollout = {k: np.stack(v) for k, v in buf.items()}
        rollout.update(time_limit_fields(results))
        rollout["last_obs"] = self.obs
        metrics = self.agent.update(rollout)
        self.env_steps += cfg.rollout_length * cfg.n_envs
        self.loops += 1
        if finished:
            metrics["train_return"] = float(np.mean(finished))
        metrics["batch_reward_mean"] = float(rollout["rewards"].mean())
        metrics["option_switch_rate"] = switches / (cfg.rollout_length * cfg.n_envs)
        return metrics

    def evaluate_on(self, env: gym.Env, episodes: int, seed: int) -> list[float]:
        """Returns of ``episodes`` episodes of the deterministic agent (greedy options,
        termination where β ≥ ½, mean actions) on ``env``, reset with seeds ``seed, …``."""
        policy = self.acting_policy(rng=np.random.default_rng(seed))
        ep = run_episodes([env], policy, n_episodes=episodes, seeds=range(seed, seed + episodes))
        return ep.returns.tolist()

    def acting_policy(self, deterministic: bool = True, rng: np.random.Generator | None = None,
                      task: Any = None) -> EpisodePolicy:
        """:meth:`taskrl.trainers.base.Trainer.acting_policy`: options and actions
        (deterministic: greedy options, termination where β ≥ ½, mean actions)."""
        refuse_task(task, "Option-Critic")
        gen = policy_rng(rng)
        state: dict[str, Any] = {}

        def policy(obs: np.ndarray, first: np.ndarray) -> np.ndarray:
            if first.all() or len(state.get("option", ())) != len(obs):
                state["option"] = np.zeros(len(obs), np.int32)
            state["option"], a, _ = self.agent.act(obs, state["option"], first, gen,
                                                   deterministic=deterministic)
            return a

        return policy

    # ---- checkpoints ------------------------------------------------------------------
    def state_arrays(self) -> dict[str, np.ndarray]:
        out = super().state_arrays()
        out["oc/option"] = self.option
        out["oc/first"] = self.first
        return out

    def load_state(self, arrays: dict[str, np.ndarray], meta: dict[str, Any]) -> None:
        super().load_state(arrays, meta)
        self.option = arrays["oc/option"].copy()
        self.first = arrays["oc/first"].copy()
