"""Experiment tracking beside TensorBoard: Weights & Biases, optional (``pip install
'taskrl[wandb]'``), off unless a project is named (``taskrl train ... --wandb PROJECT``,
``taskrl.train(..., wandb_project=...)`` or ``TASKRL_WANDB_PROJECT``, which sweeps' trials
inherit).

The W&B run lives in the run dir (``RUN_DIR/wandb/``) under an id derived from the run dir's
full path, so ``taskrl resume`` continues the same W&B run (rows W&B already holds are not sent
twice: W&B drops steps at or below its last one). ``WANDB_MODE=offline`` keeps everything on
disk for ``wandb sync`` later; a machine without network needs it.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path
from typing import Any

from taskrl.errors import TaskRLError

PROJECT_ENV = "TASKRL_WANDB_PROJECT"


def wandb_project(explicit: str | None = None) -> str | None:
    """The W&B project to log to: ``explicit``, else ``$TASKRL_WANDB_PROJECT``, else None."""
    return explicit or os.environ.get(PROJECT_ENV) or None


def wandb_run_id(run_dir: Path) -> str:
    """A stable W&B run id for ``run_dir`` (16 hex of its resolved path)."""
    return hashlib.sha256(str(Path(run_dir).resolve()).encode()).hexdigest()[:16]


class WandbWriter:
    """``add_scalar(tag, value, step)`` / ``close()``, as tensorboardX's writer, into a W&B run
    (``step`` = env steps)."""

    def __init__(self, run_dir: Path, project: str, config: dict[str, Any]) -> None:
        try:
            import wandb
        except ImportError:
            raise TaskRLError("--wandb needs Weights & Biases: pip install 'taskrl[wandb]' (or "
                              "drop --wandb / TASKRL_WANDB_PROJECT)") from None
        os.environ.setdefault("WANDB_SILENT", "true")
        self.run = wandb.init(project=project, name=Path(run_dir).name, id=wandb_run_id(run_dir),
                              resume="allow", dir=str(run_dir), config=config)

    def add_scalar(self, tag: str, value: float, step: int) -> None:
        self.run.log({tag: value}, step=int(step))

    def close(self) -> None:
        self.run.finish()


class FanOut:
    """One writer interface over several (TensorBoard and W&B)."""

    def __init__(self, *writers: Any) -> None:
        self.writers = writers

    def add_scalar(self, tag: str, value: float, step: int) -> None:
        for w in self.writers:
            w.add_scalar(tag, value, step)

    def close(self) -> None:
        for w in self.writers:
            w.close()
