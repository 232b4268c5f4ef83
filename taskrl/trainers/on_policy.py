"""What the on-policy trainers (PPO, HiPPO) share: the sampler's worker processes, the
evaluation entry point and the checkpoint layout of agent + sampler + counters."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from taskrl.checkpoint import arrays_to_leaves, leaves_to_arrays
from taskrl.rollout.episodes import EVAL_SEED
from taskrl.rollout.sampler import SharedMemorySampler
from taskrl.rollout.vector import StepResult
from taskrl.trainers.base import SamplerTrainer

__all__ = ["EVAL_SEED", "OnPolicyTrainer", "time_limit_fields"]


def time_limit_fields(results: list[StepResult]) -> dict[str, np.ndarray]:
    """Rollout keys ``truncated (T, N)`` bool and ``final_obs (T, N, d)`` float32 (zeros where
    not truncated) from a rollout's step results: what the agents' ``update`` needs to bootstrap
    a time-limit truncation, r_t + γ V(final_obs_t) (session plan, interface 2)."""
    truncated = np.stack([r.truncated for r in results])
    final_obs = np.stack([r.final_obs for r in results]).astype(np.float32)
    final_obs[~truncated] = 0.0
    return {"truncated": truncated, "final_obs": final_obs}


class OnPolicyTrainer(SamplerTrainer):
    """Base of :class:`~taskrl.trainers.ppo.PPOTrainer` and
    :class:`~taskrl.trainers.hippo.HiPPOTrainer`. Subclasses set ``config``, ``agent`` (with
    ``state_leaves`` / ``load_state_leaves``), ``sampler``, ``eval_env``, ``obs``, ``rng``,
    ``env_steps``, ``loops`` and implement ``train_loop`` and ``evaluate_on``; they extend the
    checkpoint methods with their own arrays. With ``sampler_workers > 0`` the trainer owns
    worker processes: call :meth:`close` (``Run.train`` does) or use it as a context manager."""

    config: Any
    agent: Any
    sampler: SharedMemorySampler
    eval_env: gym.Env
    obs: np.ndarray
    rng: np.random.Generator
    env_steps: int
    loops: int

    # ---- checkpoints ------------------------------------------------------------------
    def state_arrays(self) -> dict[str, np.ndarray]:
        out = leaves_to_arrays(self.agent.state_leaves())
        out.update(self.sampler.state_arrays(self.obs))
        return out

    def state_meta(self) -> dict[str, Any]:
        return {"env_steps": self.env_steps, "loops": self.loops,
                "rng": self.rng.bit_generator.state, "envs": self.sampler.state_meta()}

    def load_state(self, arrays: dict[str, np.ndarray], meta: dict[str, Any]) -> None:
        self.agent.load_state_leaves(arrays_to_leaves(arrays))
        self.obs = self.sampler.load_state(arrays, meta["envs"])
        self.env_steps, self.loops = int(meta["env_steps"]), int(meta["loops"])
        self.rng.bit_generator.state = meta["rng"]
