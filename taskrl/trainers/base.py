"""The contract between an algorithm's training loop and :class:`taskrl.run.Run`."""

from __future__ import annotations

from typing import Any, Protocol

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
        """Restore from :meth:`state_arrays` / :meth:`state_meta`."""
