"""The contract between an algorithm's training loop and :class:`taskrl.run.Run`."""

from __future__ import annotations

from typing import Any, Protocol, Self

import numpy as np


class Trainer(Protocol):
    """One algorithm's loop. ``Run`` owns the run dir, logging, checkpoints and schedule."""

    env_steps: int
    """Environment steps taken so far."""

    def train_loop(self) -> dict[str, float]:
        """Collect data and learn for one loop; returns scalar training metrics."""

    def evaluate(self) -> dict[str, Any]:
        """Evaluate on the fixed eval tasks; returns ``eval_return`` and per-task returns."""

    def state_arrays(self) -> dict[str, np.ndarray]:
        """Everything a resumed run needs, as named numpy arrays (no pickle)."""

    def state_meta(self) -> dict[str, Any]:
        """JSON-serialisable counters and RNG states."""

    def load_state(self, arrays: dict[str, np.ndarray], meta: dict[str, Any]) -> None:
        """Restore from :meth:`state_arrays` / :meth:`state_meta`. A trainer whose layout
        changed may also define ``upgrade_checkpoint_arrays(arrays) -> arrays``, which
        :class:`~taskrl.run.Run` applies to a checkpoint before checking it (V-MPO: GTrXL
        params of the per-layer layout)."""

    def acting_policy(self, deterministic: bool = True, rng: np.random.Generator | None = None,
                      task: Any = None) -> Any:
        """The trained policy as an :data:`~taskrl.rollout.episodes.EpisodePolicy`
        ``policy(obs (N, d), first (N,)) -> actions (N, act_dim)`` that keeps its own memory
        (core state, skill schedule, option) between calls and clears it where ``first``;
        ``task``: the task it acts for (task families: a task vector; DIAYN: a skill index;
        the others take none). What the evaluation plays and :func:`taskrl.load` wraps."""


def refuse_task(task: Any, algo: str) -> None:
    """One-line error when a task is passed to a policy that takes none."""
    if task is not None:
        from taskrl.errors import TaskRLError

        raise TaskRLError(f"{algo} policies are not task-conditioned; call act() without task=")


def policy_rng(rng: np.random.Generator | None) -> np.random.Generator:
    """The Generator a stochastic policy draws from (a fresh unseeded one when none is given)."""
    return np.random.default_rng() if rng is None else rng


class SamplerTrainer:
    """What trainers that step their envs through a ``SharedMemorySampler`` (``self.sampler``)
    and evaluate on ``self.eval_env`` share: ``evaluate`` (mean return of ``evaluate_on``
    from ``EVAL_SEED``), ``close`` (stop the sampler's workers, idempotent) and the context
    manager. A subclass implements ``evaluate_on(env, episodes, seed) -> list[float]``."""

    sampler: Any
    eval_env: Any
    config: Any

    def evaluate_on(self, env: Any, episodes: int, seed: int) -> list[float]:
        raise NotImplementedError

    def evaluate(self) -> dict[str, Any]:
        from taskrl.rollout.episodes import EVAL_SEED

        returns = self.evaluate_on(self.eval_env, self.config.eval_episodes, seed=EVAL_SEED)
        return {"eval_return": float(np.mean(returns)), "eval_returns": returns}

    def close(self) -> None:
        """Stop the sampler's worker processes (idempotent)."""
        self.sampler.close()

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
