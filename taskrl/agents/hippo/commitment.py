"""HiPPO's random time-commitment (thesis 001 §2.5, Algorithm 1; docs/originals.md "HiPPO").

Per env, at every manager decision a period ``p ~ uniform{P_min, …, P_max}`` is drawn (with
the caller's ``numpy.random.Generator``) and the chosen skill runs for exactly ``p`` steps;
``P_min = P_max = p`` gives a fixed commitment and ``P_min = P_max = 1`` a manager that
chooses at every step. ``count`` is the number of steps the current skill has already run
*before* the current step, so at a decision ``count = 0`` and

    time_remaining = (p − count) / P_max ∈ {p/P_max, (p − 1)/P_max, …, 1/P_max}

over the p steps of one commitment. The next decision comes when ``count`` reaches ``p``, or
at the first step after :meth:`TimeCommitment.reset` (an episode boundary).

Use per env step::

    step = tc.step()            # decision flags, time_remaining, period for this step
    # manager picks z where step.decision; skills act with time_remaining
    ... env.step ...
    tc.reset(dones)             # episodes that ended start with a decision
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np


class CommitmentStep(NamedTuple):
    """What one call of :meth:`TimeCommitment.step` returns, all ``(N,)``."""

    decision: np.ndarray
    """bool: the manager chooses a new skill at this step."""
    time_remaining: np.ndarray
    """float32: (p − count) / P_max for this step."""
    period: np.ndarray
    """int64: the period p of the commitment this step belongs to."""


class TimeCommitment:
    """Vectorised time-commitment schedule for ``n_envs`` envs; see the module docstring."""

    def __init__(self, n_envs: int, p_min: int, p_max: int, rng: np.random.Generator) -> None:
        if not 1 <= p_min <= p_max:
            raise ValueError(f"need 1 <= p_min <= p_max, got p_min={p_min}, p_max={p_max}")
        self.n_envs, self.p_min, self.p_max, self.rng = n_envs, int(p_min), int(p_max), rng
        self.period = np.zeros(n_envs, np.int64)
        self.count = np.zeros(n_envs, np.int64)
        self.pending = np.ones(n_envs, bool)  # a decision is due at the next step

    @property
    def mean_period(self) -> float:
        """E[p] = (P_min + P_max) / 2, the divisor of the manager loss."""
        return 0.5 * (self.p_min + self.p_max)

    def sample_periods(self, size: int) -> np.ndarray:
        """``size`` draws of p ~ uniform{P_min..P_max} (int64)."""
        return self.rng.integers(self.p_min, self.p_max + 1, size=size, dtype=np.int64)

    def step(self) -> CommitmentStep:
        """Advance one env step for every env: envs whose commitment ran out (or that were
        reset) draw a new p and get ``decision = True``; returns this step's flags,
        time-remaining and period, then counts the step."""
        decision = self.pending | (self.count >= self.period)
        n_new = int(decision.sum())
        if n_new:
            self.period[decision] = self.sample_periods(n_new)
            self.count[decision] = 0
        time_remaining = ((self.period - self.count) / self.p_max).astype(np.float32)
        out = CommitmentStep(decision, time_remaining, self.period.copy())
        self.count += 1
        self.pending[:] = False
        return out

    def reset(self, mask: np.ndarray | None = None) -> None:
        """Force a decision at the next step for the envs in ``mask`` (bool ``(N,)``; all
        envs when ``None``), e.g. those whose episode just ended."""
        if mask is None:
            self.pending[:] = True
        else:
            self.pending |= np.asarray(mask, bool)

    # ---- checkpoints --------------------------------------------------------------------
    def state_arrays(self) -> dict[str, np.ndarray]:
        """The schedule state as arrays (the Generator's state is the caller's to save, e.g.
        ``rng.bit_generator.state`` in the checkpoint meta)."""
        return {"period": self.period.copy(), "count": self.count.copy(),
                "pending": self.pending.copy()}

    def load_state_arrays(self, arrays: dict[str, np.ndarray]) -> None:
        for name in ("period", "count", "pending"):
            value = np.asarray(arrays[name])
            if value.shape != (self.n_envs,):
                raise ValueError(f"{name}: shape {value.shape} != ({self.n_envs},)")
            getattr(self, name)[:] = value
