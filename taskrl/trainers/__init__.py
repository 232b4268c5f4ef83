"""Training loops, one per algorithm, behind the :class:`~taskrl.trainers.base.Trainer` protocol."""

from __future__ import annotations

from typing import Any

from taskrl.errors import TaskRLError
from taskrl.trainers.base import Trainer


def make_trainer(config: Any) -> Trainer:
    """Build the trainer for ``config.algo``."""
    if config.algo == "hindsight":
        from taskrl.trainers.hindsight import HindsightTrainer

        return HindsightTrainer(config)
    if config.algo == "vmpo":
        from taskrl.trainers.vmpo import VMPOTrainer

        return VMPOTrainer(config)
    if config.algo == "ppo":
        from taskrl.trainers.ppo import PPOTrainer

        return PPOTrainer(config)
    if config.algo == "hippo":
        from taskrl.trainers.hippo import HiPPOTrainer

        return HiPPOTrainer(config)
    if config.algo == "diayn":
        from taskrl.trainers.diayn import DIAYNTrainer

        return DIAYNTrainer(config)
    if config.algo == "option_critic":
        from taskrl.trainers.option_critic import OptionCriticTrainer

        return OptionCriticTrainer(config)
    if config.algo == "hiro":
        from taskrl.trainers.hiro import HIROTrainer

        return HIROTrainer(config)
    raise TaskRLError(f"unknown algo {config.algo!r}; valid: hindsight, vmpo, ppo, hippo, "
                      "diayn, option_critic, hiro")


__all__ = ["Trainer", "make_trainer"]
