"""The sweep-backend contract: trials in, progress out, results home.

A *trial* is one ordinary taskrl run — ``taskrl train PRESET key=value ... --run-dir DIR`` (or
``taskrl resume DIR``) — so every trial's run directory is a normal run directory that
``taskrl report`` / :func:`taskrl.run.read_metrics` read. A :class:`SweepBackend` decides where
and how many trials run at once (local processes, or Ray actors on a cluster); callers
only ``submit`` trials, ``poll`` / ``wait`` for progress (pending / running / done / failed, best
current eval return) and read ``results``.

What a backend owes its caller, whichever machine ran the trial:

- when ``wait`` returns, every trial's ``run_dir`` (config.yaml, metrics.jsonl, eval/, tb/,
  curve) is on the caller's machine at the path the trial names;
- a trial's final state is ``done`` (its command exited 0) or ``failed`` (with an ``error``
  line that says where its log is); ``cancel`` stops running trials and fails pending ones.

A remote backend is free to retry a failed trial as ``taskrl resume`` (a run resumes exactly
from its last checkpoint), which is why a trial is a run directory rather than a process.
"""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from enum import Enum
from pathlib import Path
from typing import Protocol, Self, runtime_checkable

from taskrl.errors import TaskRLError
from taskrl.stop import EXIT_STOPPED, StopRequest


class TrialState(str, Enum):
    PENDING = "pending"
    RUNNING = "running"
    DONE = "done"
    FAILED = "failed"
    STOPPED = "stopped"
    """Stopped by a signal after its checkpoint (exit status 75, :mod:`taskrl.stop`), or never
    started because the sweep was stopped: ``taskrl sweep --resume`` continues it."""


@dataclass(frozen=True)
class Trial:
    """One run of a sweep.

    ``preset`` + ``overrides`` (``key=value`` strings, the seed among them) train a new run in
    ``run_dir``; ``resume=True`` continues the run already in ``run_dir`` instead (its
    ``overrides`` may only be ``total_steps=N``, a new budget: ``taskrl resume``). ``command``
    replaces the taskrl command entirely (a benchmark's peer learner, e.g. Stable-Baselines3),
    still with ``run_dir`` as the place its results go. ``log`` receives the trial's stdout and
    stderr (None: stdout is discarded, stderr goes to the caller's stderr). ``name`` identifies
    the trial in progress lines (default: the run dir's path).
    """

    run_dir: Path
    preset: str | None = None
    overrides: tuple[str, ...] = ()
    resume: bool = False
    command: tuple[str, ...] | None = None
    log: Path | None = None
    name: str = ""

    def __post_init__(self) -> None:
        object.__setattr__(self, "run_dir", Path(self.run_dir))
        object.__setattr__(self, "overrides", tuple(self.overrides))
        if self.command is not None:
            object.__setattr__(self, "command", tuple(self.command))
        if not self.name:
            object.__setattr__(self, "name", str(self.run_dir))
        if self.command is None and not self.resume and self.preset is None:
            raise TaskRLError(f"trial {self.name}: give a preset, resume=True or a command")

    def argv(self, python: str = sys.executable) -> list[str]:
        """The command line that runs this trial (``python`` is the interpreter to use)."""
        if self.command is not None:
            return list(self.command)
        if self.resume:
            return [python, "-m", "taskrl.cli", "resume", str(self.run_dir), *self.overrides,
                    "--no-progress"]
        return [python, "-m", "taskrl.cli", "train", str(self.preset), *self.overrides,
                "--run-dir", str(self.run_dir), "--no-progress"]


@dataclass
class TrialResult:
    """Where a trial stands. ``env_steps`` / ``eval_return`` are the last ones in its
    metrics.jsonl (None before its first row / first evaluation)."""

    trial: Trial
    state: TrialState = TrialState.PENDING
    returncode: int | None = None
    error: str | None = None
    wall_s: float | None = None
    env_steps: int | None = None
    eval_return: float | None = None
    attempts: int = 0
    """How many times the trial was started (a retry after a lost node or process adds one)."""
    node: str | None = None
    """Where its latest attempt runs (a remote backend's node; None: this machine)."""
    note: str | None = None
    """Why a trial went back to pending (a remote backend's retry), for progress lines."""

    @property
    def finished(self) -> bool:
        return self.state in (TrialState.DONE, TrialState.FAILED, TrialState.STOPPED)


@dataclass
class SweepProgress:
    """Counts per state, and the best current eval return over all trials (None before any
    evaluation)."""

    pending: int = 0
    running: int = 0
    done: int = 0
    failed: int = 0
    stopped: int = 0
    best_eval_return: float | None = None
    best_trial: str | None = None
    changed: list[TrialResult] = field(default_factory=list)
    """Trials whose state changed since the previous ``poll``."""

    @property
    def total(self) -> int:
        return self.pending + self.running + self.done + self.failed + self.stopped

    @property
    def finished(self) -> bool:
        return self.pending == 0 and self.running == 0

    def line(self) -> str:
        best = ("" if self.best_eval_return is None
                else f"; best eval return {self.best_eval_return:.3f} ({self.best_trial})")
        stopped = f", {self.stopped} stopped" if self.stopped else ""
        return (f"{self.done}/{self.total} done, {self.running} running, {self.failed} failed"
                f"{stopped}, {self.pending} pending{best}")


@runtime_checkable
class SweepBackend(Protocol):
    """Runs :class:`Trial` s; see the module docstring for what a backend guarantees.

    A backend is made through the registry, ``SWEEP_BACKENDS.make(name, jobs=..., **options)``,
    and used as a context manager (leaving the block cancels whatever still runs)."""

    name: str

    def submit(self, trials: Iterable[Trial]) -> None:
        """Queue trials (names must be unique within the sweep); they start when there is room."""

    def poll(self) -> SweepProgress:
        """Advance without blocking: collect finished trials, start queued ones, report."""

    def wait(self, on_progress: Callable[[SweepProgress], None] | None = None,
             fail_fast: bool = False) -> list[TrialResult]:
        """Block until every trial has finished; ``on_progress`` is called after each poll that
        changed something (a trial's state, or the best current eval return). ``fail_fast`` cancels the rest at the first failure. Returns
        :meth:`results`."""

    def results(self) -> list[TrialResult]:
        """Every submitted trial's result, in submission order."""

    def cancel(self) -> None:
        """Stop running trials, fail pending ones."""

    def interrupt(self, signum: int) -> None:
        """A graceful stop: send ``signum`` to every running trial (each checkpoints and exits
        with status 75, then counts as ``stopped``), start nothing more, and mark the pending
        trials ``stopped``; :meth:`wait` returns once the running ones have exited."""

    def __enter__(self) -> Self: ...

    def __exit__(self, *exc: object) -> None: ...


class PollingBackend:
    """What every backend built on :meth:`SweepBackend.poll` shares: :meth:`wait` (poll every
    ``poll_interval`` seconds until done) and :meth:`results` (``_results`` by name, in
    ``_order``). ``_progress`` (the counts ``poll`` returns) reads ``_results`` and
    ``_changed``. A subclass sets those attributes and implements ``poll`` and ``cancel``;
    ``poll`` honours ``_fail_fast``."""

    poll_interval: float
    _fail_fast: bool
    _results: dict[str, TrialResult]
    _order: list[str]
    _changed: list[TrialResult]

    def poll(self) -> SweepProgress:
        raise NotImplementedError

    def wait(self, on_progress: Callable[[SweepProgress], None] | None = None,
             fail_fast: bool = False, stop: StopRequest | None = None) -> list[TrialResult]:
        """:meth:`SweepBackend.wait`; ``stop``: a :class:`~taskrl.stop.StopRequest` whose
        signal, once it comes, is passed on to the trials (:meth:`SweepBackend.interrupt`)."""
        first, self._fail_fast, best, passed_on = True, fail_fast, None, False
        while True:
            if stop is not None and stop.requested and not passed_on:
                self.interrupt(stop.signum)  # type: ignore[attr-defined]
                passed_on = True
            progress = self.poll()
            if on_progress is not None and (progress.changed or first
                                            or progress.best_eval_return != best):
                on_progress(progress)
            first, best = False, progress.best_eval_return
            if progress.finished:
                return self.results()
            time.sleep(self.poll_interval)

    def results(self) -> list[TrialResult]:
        return [self._results[n] for n in self._order]

    def _progress(self) -> SweepProgress:
        """Counts per state, the best current eval return, and the trials changed since the
        last call (``_changed``, emptied here)."""
        counts = {s: 0 for s in TrialState}
        best: TrialResult | None = None
        for r in self._results.values():
            counts[r.state] += 1
            if r.eval_return is not None and (best is None or r.eval_return > best.eval_return):
                best = r
        changed, self._changed = self._changed, []
        return SweepProgress(
            pending=counts[TrialState.PENDING], running=counts[TrialState.RUNNING],
            done=counts[TrialState.DONE], failed=counts[TrialState.FAILED],
            stopped=counts[TrialState.STOPPED],
            best_eval_return=None if best is None else best.eval_return,
            best_trial=None if best is None else best.trial.name, changed=changed,
        )


def stopped_by_signal(code: int | None, interrupted: int | None) -> bool:
    """Whether a trial's exit ``code`` means the stop signal ended it: it checkpointed
    (:data:`~taskrl.stop.EXIT_STOPPED`), or the sweep's signal ``interrupted`` came before its
    first loop (killed by that signal, nothing to checkpoint yet)."""
    return code == EXIT_STOPPED or (interrupted is not None and code == -interrupted)


def stopped_note(code: int | None) -> str:
    """What a trial that exited with ``code`` (:data:`~taskrl.stop.EXIT_STOPPED`) left."""
    if code == EXIT_STOPPED:
        return "exit code 75: checkpointed on a stop signal; continue with `taskrl sweep --resume`"
    return (f"exit code {code}: stopped by the signal before its first loop; `taskrl sweep "
            "--resume` starts it again")


def stop_pending(pending: Iterable[TrialResult], changed: list[TrialResult]) -> None:
    """Mark trials that never started ``stopped`` (:meth:`SweepBackend.interrupt`)."""
    for r in pending:
        r.state, r.error = TrialState.STOPPED, "not started: the sweep was stopped"
        changed.append(r)


def latest_metrics(run_dir: Path) -> tuple[int | None, float | None]:
    """(last env_steps, last eval_return) of a run directory's metrics.jsonl, via
    :func:`taskrl.run.read_metrics`; (None, None) when there is none yet."""
    from taskrl.run import read_metrics

    try:
        rows = read_metrics(run_dir)
    except (OSError, ValueError):  # a row being written right now
        return None, None
    steps = rows[-1].get("env_steps") if rows else None
    evals = [r["eval_return"] for r in rows if r.get("eval_return") is not None]
    return steps, (float(evals[-1]) if evals else None)


def seed_trials(preset: str, overrides: Sequence[str], seeds: Iterable[int], out: Path,
                log: bool = True) -> list[Trial]:
    """``taskrl sweep``'s trials: one run per seed in ``out/seed<N>`` (log ``out/seed<N>.log``)."""
    return [Trial(run_dir=out / f"seed{s}", preset=preset, overrides=(f"seed={s}", *overrides),
                  log=out / f"seed{s}.log" if log else None, name=f"seed {s}") for s in seeds]


def _load_prctl() -> Callable[..., int] | None:
    if not sys.platform.startswith("linux"):
        return None
    import ctypes

    try:
        return ctypes.CDLL(None, use_errno=True).prctl
    except (OSError, AttributeError):
        return None


_PRCTL = _load_prctl()  # resolved here, not in the forked child (no dlopen after fork)


def die_with_parent() -> None:
    """``preexec_fn`` of a trial's process: on Linux, SIGKILL it when the process that started
    it dies (a killed sweep driver or a lost Ray worker leaves no orphan trial still writing
    its run dir); elsewhere nothing. Only an already-resolved libc call runs in the child."""
    if _PRCTL is not None:
        _PRCTL(1, 9)  # PR_SET_PDEATHSIG, SIGKILL


def default_jobs() -> int:
    """Half the CPU cores (a taskrl run uses about two: env stepping and XLA)."""
    return max(1, (os.cpu_count() or 2) // 2)


def run_trials(backend: SweepBackend, trials: Sequence[Trial], fail_fast: bool = False,
               echo: Callable[[str], None] | None = print,
               on_done: Callable[[TrialResult], None] | None = None,
               on_change: Callable[[TrialResult], None] | None = None) -> list[TrialResult]:
    """Submit ``trials``, wait, and print a line per state change plus the progress line
    (counts and the best current eval return) whenever a trial finishes or the best eval
    return moves; ``on_done(result)`` runs as each trial finishes successfully and
    ``on_change(result)`` at every state change (so a caller's bookkeeping survives the caller
    being killed later).

    Returns the results; raises nothing for failed trials (check ``state``)."""
    t0 = time.time()
    best: list[float | None] = [None]

    def report(p: SweepProgress) -> None:
        if on_change is not None:
            for r in p.changed:
                on_change(r)
        if on_done is not None:
            for r in p.changed:
                if r.state is TrialState.DONE:
                    on_done(r)
        if echo is None:
            return
        for r in p.changed:
            if r.state is TrialState.PENDING and r.note:
                echo(f"{r.trial.name}: {r.note}")
            elif r.state is TrialState.RUNNING:
                where = f" on {r.node}" if r.node else ""
                echo(f"started {r.trial.name}{where}: {' '.join(r.trial.argv()[1:])}")
            elif r.state is TrialState.DONE:
                echo(f"{r.trial.name}: done in {r.wall_s:.0f} s")
            elif r.state is TrialState.FAILED:
                echo(f"{r.trial.name}: FAILED ({r.error})")
            elif r.state is TrialState.STOPPED:
                echo(f"{r.trial.name}: stopped ({r.error})")
        if any(r.finished for r in p.changed) or p.best_eval_return != best[0]:
            echo(f"[{time.time() - t0:.0f} s] {p.line()}")
        best[0] = p.best_eval_return

    with backend, StopRequest() as stop:  # a stop signal goes on to the trials
        backend.submit(trials)
        return backend.wait(on_progress=report, fail_fast=fail_fast, stop=stop)
