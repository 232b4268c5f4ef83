"""taskrl: multi-task and meta reinforcement learning.

``taskrl.train(preset_or_config, **overrides)`` trains a run, ``taskrl.load(run_dir)`` gives
its policy for a plain gymnasium loop (:mod:`taskrl.api`); both import JAX on first use.
"""

from __future__ import annotations

from typing import Any

__version__ = "0.1.0"
__all__ = ["__version__", "load", "train"]


def __getattr__(name: str) -> Any:
    if name in ("train", "load", "Policy"):
        from taskrl import api

        return getattr(api, name)
    raise AttributeError(f"module 'taskrl' has no attribute {name!r}")
