"""A training run: run directory, seeding, logging, evaluation schedule, checkpoints, resume.

Run directory layout::

    config.yaml          resolved config
    metrics.jsonl        one row per train loop (and eval rows carry ``eval_return``)
    tb/                  TensorBoard event files
    eval/evals.jsonl     per-task returns of every evaluation on the fixed eval tasks
    checkpoints/         ckpt_<env_steps>.npz (atomic; the latest ``keep_checkpoints``)
    curve.png            learning curve, written at the end
"""

from __future__ import annotations

import json
import math
import os
import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from taskrl.atomic import write_atomic
from taskrl.checkpoint import (
    CheckpointError,
    checkpoint_path,
    list_checkpoints,
    prune_checkpoints,
    save_checkpoint,
    verify_checkpoint,
)
from taskrl.config import RunConfig
from taskrl.errors import NonFiniteEnvError, TaskRLError
from taskrl.rundir import load_config, read_jsonl, read_metrics, write_jsonl
from taskrl.runlock import LOCK_NAME, RunLock
from taskrl.stop import RunStopped, StopRequest
from taskrl.trainers import Trainer, make_trainer


class NonFiniteLossError(TaskRLError):
    """A training metric, or an env's observation or reward (:class:`NonFiniteEnvError`),
    became NaN or infinite; the run stops and keeps its last good checkpoint."""


def default_run_dir(config: RunConfig, root: Path = Path("runs")) -> Path:
    stamp = time.strftime("%Y%m%d-%H%M%S")
    return root / config.preset / f"seed{config.seed}-{stamp}"


def _check_new_run_dir(run_dir: Path) -> None:
    """Refuse a ``--run-dir`` that is a file, holds files, or cannot be created."""
    if run_dir.exists() and not run_dir.is_dir():
        raise TaskRLError(f"--run-dir {run_dir} is a file, not a directory; pick another "
                          "--run-dir")
    if run_dir.is_dir() and any(p.name != LOCK_NAME for p in run_dir.iterdir()):
        raise TaskRLError(
            f"run dir {run_dir} already exists; use `taskrl resume {run_dir}` or pick "
            "another --run-dir"
        )
    parent = run_dir
    while not parent.exists() and parent != parent.parent:
        parent = parent.parent
    if not parent.is_dir() or not os.access(parent, os.W_OK | os.X_OK):
        raise TaskRLError(f"cannot create run dir {run_dir}: {parent} is not a writable "
                          "directory; pick another --run-dir")


@dataclass
class RunResult:
    run_dir: Path
    env_steps: int
    final_eval_return: float | None
    curve_png: Path | None


class Run:
    """Owns one run directory and drives a :class:`Trainer` through its schedule."""

    def __init__(self, run_dir: Path, config: RunConfig, trainer: Trainer) -> None:
        self.run_dir = Path(run_dir)
        self.config = config
        self.trainer = trainer
        self.ckpt_dir = self.run_dir / "checkpoints"
        self.metrics_path = self.run_dir / "metrics.jsonl"
        self.evals_path = self.run_dir / "eval" / "evals.jsonl"
        self.last_eval: float | None = None
        self.checkpoint: Path | None = None
        """The checkpoint this run was restored from (None: it starts from scratch)."""
        self.notes: list[str] = []
        """What opening the run dir found and did (damaged checkpoints skipped, torn log
        lines dropped), one line each, for the CLI to print."""
        self.result: RunResult | None = None
        """What :meth:`train` returned, kept by :func:`taskrl.train`."""
        self.lock: RunLock | None = None
        """The run dir's one-writer lock (:mod:`taskrl.runlock`), held from :meth:`create` /
        :meth:`resume` until :meth:`close` (which :meth:`train` calls at its end)."""

    # ---- construction -----------------------------------------------------------------
    @classmethod
    def create(cls, config: RunConfig, run_dir: Path | None = None) -> Run:
        """Start a new run; an existing non-empty run dir is never overwritten. The config is
        validated and the trainer built before anything is written: a run dir exists only
        for a run that could start."""
        config.validate()
        run_dir = Path(run_dir) if run_dir is not None else default_run_dir(config)
        _check_new_run_dir(run_dir)
        trainer = make_trainer(config)
        lock = RunLock(run_dir)
        try:
            lock.acquire()
            _check_new_run_dir(run_dir)  # again under the lock: a writer that just finished
            (run_dir / "eval").mkdir(parents=True, exist_ok=True)
            write_atomic(run_dir / "config.yaml", yaml.safe_dump(config.to_dict(),
                                                                 sort_keys=False))
        except OSError as exc:
            lock.release()
            _close(trainer)
            raise TaskRLError(f"cannot create run dir {run_dir}: {exc.strerror or exc}; pick "
                              "another --run-dir") from None
        except BaseException:
            lock.release()
            _close(trainer)
            raise
        run = cls(run_dir, config, trainer)
        run.lock = lock
        return run

    @classmethod
    def open(cls, run_dir: Path, eval_deterministic: bool | None = None) -> Run:
        """Read-only: the run in ``run_dir`` restored from its newest good checkpoint, without
        changing anything on disk (``eval``, ``transfer``, ``skills``). No checkpoint at all,
        or none that fits, is a one-line :class:`TaskRLError`.

        ``eval_deterministic``: evaluate the policy mean (True) or sample it (False) instead of
        what the run's config says, for configs that have the choice (V-MPO's Meta-World
        evaluation); on any other config a one-line error. The config on disk is unchanged."""
        run_dir = Path(run_dir)
        config = load_config(run_dir)
        if eval_deterministic is not None:
            if not hasattr(config, "eval_deterministic"):
                raise TaskRLError(f"{run_dir} is a run of algo {config.algo}, whose evaluation "
                                  "has no deterministic/stochastic choice (it plays the policy mean); "
                                  "drop --deterministic / --stochastic")
            config = replace(config, eval_deterministic=eval_deterministic)
        if not list_checkpoints(run_dir / "checkpoints"):
            raise TaskRLError(f"{run_dir} has no checkpoint to evaluate; train it first "
                              f"(`taskrl resume {run_dir}`)")
        run = cls(run_dir, config, make_trainer(config))
        try:
            run._restore(write=False)
        except BaseException:
            _close(run.trainer)
            raise
        return run

    @classmethod
    def resume(cls, run_dir: Path, total_steps: int | None = None) -> Run:
        """Reopen ``run_dir`` at its newest good checkpoint (from scratch if it has none).

        ``total_steps``: a new budget (a finished run trains on to it; no trainer reads the
        budget, so the run continues as one started with it would, except for the evaluation
        and checkpoint every run makes at its last step). It is written to ``config.yaml``;
        one below the checkpoint's step is a one-line :class:`TaskRLError`.

        Every checkpoint is verified against the trainer's state before use
        (:func:`~taskrl.checkpoint.verify_checkpoint`); damaged ones newer than the one used
        are renamed ``*.npz.bad`` and reported in :attr:`notes`. The logs are cut back to the
        checkpoint's step (a torn last line dropped), so the resumed run writes the same rows
        as an uninterrupted one. If checkpoints exist but none is good, or a log is damaged
        before its last line, nothing is changed and a one-line error says what is wrong."""
        run_dir = Path(run_dir)
        config = load_config(run_dir)
        lock = RunLock(run_dir).acquire()  # before anything is read for writing
        try:
            run = cls(run_dir, config, make_trainer(config))
        except BaseException:
            lock.release()
            raise
        run.lock = lock
        try:
            logs = {p: read_jsonl(p) for p in (run.metrics_path, run.evals_path)}
            run._restore(write=True)
            steps = run.trainer.env_steps
            if total_steps is not None and total_steps != config.total_steps:
                run._set_total_steps(total_steps)
            fresh = steps == 0 and not [r for r in logs[run.metrics_path][0]
                                        if r["env_steps"] == 0]
            for path, (rows, torn) in logs.items():
                # From scratch with no step-0 row: train() evaluates step 0 again.
                keep = [] if fresh else [r for r in rows if r["env_steps"] <= steps]
                if torn or len(keep) < len(rows):
                    if torn:
                        run.notes.append(f"dropped the torn last line of {path} (a kill "
                                         "during a write)")
                    write_jsonl(path, keep)
        except BaseException:
            run.close()
            raise
        return run

    def _set_total_steps(self, total_steps: int) -> None:
        steps = self.trainer.env_steps
        if isinstance(total_steps, bool) or not isinstance(total_steps, int) or total_steps < 1:
            raise TaskRLError(f"total_steps={total_steps!r} is not a positive integer")
        if total_steps < steps:
            raise TaskRLError(f"{self.run_dir} is at env step {steps}; total_steps={total_steps} "
                              f"would end before it: give at least {steps}")
        self.config = replace(self.config, total_steps=total_steps).validate()
        write_atomic(self.run_dir / "config.yaml", yaml.safe_dump(self.config.to_dict(),
                                                                  sort_keys=False))
        self.notes.append(f"total_steps set to {total_steps} in config.yaml")

    def _restore(self, write: bool) -> None:
        """Load the newest checkpoint that fits the trainer (module docstring of
        :meth:`resume`); ``write``: rename the damaged newer ones."""
        ckpts = list_checkpoints(self.ckpt_dir)
        if not ckpts:
            return
        template = {k: np.asarray(v) for k, v in self.trainer.state_arrays().items()}
        template_meta = self.trainer.state_meta()
        skipped: list[tuple[Path, str]] = []
        for path in reversed(ckpts):
            try:
                arrays, meta = verify_checkpoint(
                    path, template, template_meta,
                    getattr(self.trainer, "upgrade_checkpoint_arrays", None))
            except CheckpointError as exc:
                skipped.append((path, str(exc)))
                continue
            break
        else:
            reasons = "; ".join(why for _, why in skipped)
            raise TaskRLError(f"no usable checkpoint in {self.ckpt_dir} ({reasons}); nothing "
                              "was changed: restore a checkpoint or start a new run")
        self.trainer.load_state(arrays, meta["trainer"])
        self.last_eval = meta.get("last_eval")
        self.checkpoint = path
        for bad, why in skipped:
            if write:
                os.replace(bad, bad.with_name(bad.name + ".bad"))
            self.notes.append(f"skipped damaged checkpoint {why}"
                              + (f" (renamed to {bad.name}.bad)" if write else ""))
        if skipped:
            self.notes.append(f"using {path.name} (env step {self.trainer.env_steps})")

    # ---- the schedule -----------------------------------------------------------------
    def train(self, progress: bool = True, wandb_project: str | None = None) -> RunResult:
        """Train until ``total_steps``; evaluate, log and checkpoint on schedule. Scalars go to
        TensorBoard and, with a W&B project (``wandb_project`` or ``$TASKRL_WANDB_PROJECT``),
        to Weights & Biases too (:mod:`taskrl.tracking`)."""
        from tensorboardX import SummaryWriter
        from tqdm import tqdm

        from taskrl.tracking import FanOut, WandbWriter
        from taskrl.tracking import wandb_project as project_of

        cfg, tr = self.config, self.trainer
        if self.lock is None:  # a Run built by hand: still one writer
            self.lock = RunLock(self.run_dir).acquire()
        try:
            note = budget_note(tr, cfg.total_steps)
            if note and tr.env_steps < cfg.total_steps:
                print(f"taskrl: {note}", file=sys.stderr, flush=True)
            project = project_of(wandb_project)
            tracker = None if project is None else WandbWriter(self.run_dir, project,
                                                               cfg.to_dict())
            writer: Any = SummaryWriter(str(self.run_dir / "tb"), purge_step=tr.env_steps or None)
            if tracker is not None:
                writer = FanOut(writer, tracker)
            bar = tqdm(total=cfg.total_steps, initial=tr.env_steps, unit="step",
                       disable=not progress, dynamic_ncols=True, desc=cfg.preset)
            try:
                with StopRequest() as stop:
                    self._schedule(writer, bar, stop)
            except NonFiniteEnvError as exc:  # a simulator blow-up: stop as a non-finite loss
                raise NonFiniteLossError(
                    f"{exc} (training or evaluation after env step {tr.env_steps}); the run "
                    f"stopped and {self._kept()}; check the env (`taskrl check {cfg.env}`)"
                ) from None
            except OSError as exc:  # a full disk, a quota, a file system gone read-only
                raise TaskRLError(
                    f"cannot write to {self.run_dir} ({exc.strerror or exc}) after env step "
                    f"{tr.env_steps}; the run stopped and {self._kept()}; free space, then "
                    f"`taskrl resume {self.run_dir}`") from None
            finally:
                bar.close()
                writer.close()
                _close(tr)
            curve = self._plot()
        finally:
            self.close()
        return RunResult(self.run_dir, tr.env_steps, self.last_eval, curve)

    def close(self) -> None:
        """Stop the trainer's workers and release the run dir's lock (idempotent)."""
        _close(self.trainer)
        if self.lock is not None:
            self.lock.release()
            self.lock = None

    def _schedule(self, writer: Any, bar: Any, stop: StopRequest | None = None) -> None:
        """The loop of :meth:`train`: train, log, evaluate and checkpoint on schedule; after a
        loop in which a stop signal came (:mod:`taskrl.stop`), checkpoint and raise
        :class:`~taskrl.stop.RunStopped`."""
        cfg, tr = self.config, self.trainer
        if tr.env_steps == 0 and not read_metrics(self.run_dir):
            self._evaluate_and_log(writer, {"env_steps": 0, "loop": 0})
        while tr.env_steps < cfg.total_steps:
            before = tr.env_steps
            metrics = tr.train_loop()
            self._check_finite(metrics)
            row: dict[str, Any] = {"env_steps": tr.env_steps, "loop": tr.loops, **metrics}
            done = tr.env_steps >= cfg.total_steps
            if done or tr.env_steps // cfg.eval_every > before // cfg.eval_every:
                self._evaluate_and_log(writer, row)
            else:
                self._log(writer, row)
            saved = None
            if done or tr.env_steps // cfg.checkpoint_every > before // cfg.checkpoint_every:
                saved = self.save()
            bar.update(tr.env_steps - before)
            if self.last_eval is not None:
                bar.set_postfix(eval_return=f"{self.last_eval:.2f}", refresh=False)
            if stop is not None and stop.requested and not done:
                saved = saved or self.save()
                raise RunStopped(self.run_dir, stop.signame, tr.env_steps, saved)

    def _evaluate_and_log(self, writer: Any, row: dict[str, Any]) -> None:
        result = self.trainer.evaluate()
        self.last_eval = result["eval_return"]
        # Scalar evaluation metrics (e.g. V-MPO's train/success, test/success) also go to
        # metrics.jsonl and TensorBoard, under eval/; lists stay in eval/evals.jsonl only.
        scalars = {f"eval/{k}": v for k, v in result.items() if k != "eval_return"
                   and isinstance(v, (int, float)) and not isinstance(v, bool)}
        row = {**row, "eval_return": result["eval_return"], **scalars}
        self.evals_path.parent.mkdir(parents=True, exist_ok=True)
        with open(self.evals_path, "a") as f:
            f.write(json.dumps({"env_steps": row["env_steps"], **result}) + "\n")
        self._log(writer, row)

    def _log(self, writer: Any, row: dict[str, Any]) -> None:
        with open(self.metrics_path, "a") as f:
            f.write(json.dumps(row) + "\n")
        step = row["env_steps"]
        for key, value in row.items():
            if key not in ("env_steps", "loop") and isinstance(value, (int, float)):
                tag = key if "/" in key else ("eval/" if key.startswith("eval") else "train/") + key
                writer.add_scalar(tag, value, step)

    def _check_finite(self, metrics: dict[str, float]) -> None:
        bad = [k for k, v in metrics.items() if not math.isfinite(v)]
        if bad:
            raise NonFiniteLossError(
                f"non-finite {', '.join(bad)} after env step {self.trainer.env_steps}; the run "
                f"stopped and {self._kept()}; start a new run with a lower lr"
                + (f" (now {self.config.lr})" if hasattr(self.config, "lr") else "")
            )

    def _kept(self) -> str:
        ckpts = list_checkpoints(self.ckpt_dir)
        return f"kept its last good checkpoint {ckpts[-1]}" if ckpts else "has no checkpoint yet"

    def save(self) -> Path:
        """Write a checkpoint of the full trainer state and prune old ones."""
        path = checkpoint_path(self.ckpt_dir, self.trainer.env_steps)
        meta = {"trainer": self.trainer.state_meta(), "last_eval": self.last_eval}
        try:
            save_checkpoint(path, self.trainer.state_arrays(), meta)
        except OSError as exc:  # the temporary file is gone; the older checkpoints are intact
            raise TaskRLError(
                f"cannot write checkpoint {path} ({exc.strerror or exc}); the run stopped and "
                f"{self._kept()}, intact; free space, then `taskrl resume {self.run_dir}`"
            ) from None
        prune_checkpoints(self.ckpt_dir, self.config.keep_checkpoints)
        return path

    def _plot(self) -> Path | None:
        from taskrl.report import plot_single_run

        return plot_single_run(self.run_dir)


def budget_note(trainer: Any, total_steps: int) -> str | None:
    """What a run with this trainer will train when its loops cannot end at ``total_steps``
    exactly (None when they can): from the trainer's ``loop_size() -> (env steps per loop,
    exact, how that number comes about)``."""
    size = getattr(trainer, "loop_size", None)
    if size is None:
        return None
    steps, exact, how = size()
    if steps <= 0:
        return None
    if exact:
        end = -(-total_steps // steps) * steps
        if end == total_steps:
            return None
        return (f"total_steps={total_steps} is not a multiple of the {steps} env steps a loop "
                f"takes ({how}): the run trains to {end}")
    return (f"a loop takes at least {steps} env steps ({how}), so the run ends at the first "
            f"loop end at or past total_steps={total_steps}, up to one episode later")


def _close(trainer: Any) -> None:
    """Stop a trainer's sampler worker processes, if it has any."""
    close = getattr(trainer, "close", None)
    if close is not None:
        close()
