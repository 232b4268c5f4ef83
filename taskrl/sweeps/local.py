"""The local backend: trials as child processes on this machine, ``jobs`` at a time."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from collections import deque
from collections.abc import Iterable
from dataclasses import dataclass
from typing import IO, Any, Self

from taskrl.errors import TaskRLError
from taskrl.sweeps.base import (
    PollingBackend,
    SweepProgress,
    Trial,
    TrialResult,
    TrialState,
    default_jobs,
    die_with_parent,
    latest_metrics,
    stop_pending,
    stopped_by_signal,
    stopped_note,
)


@dataclass
class _Running:
    result: TrialResult
    proc: subprocess.Popen
    t0: float
    log: IO[Any] | None


class LocalBackend(PollingBackend):
    """A pool of local processes, each an ordinary ``taskrl train`` / ``resume`` run.

    ``jobs``: trials at once (default: half the CPU cores); ``poll_interval``: seconds between
    polls in :meth:`wait`; ``python``: the interpreter that runs taskrl trials (default: this
    one)."""

    name = "local"

    def __init__(self, jobs: int | None = None, poll_interval: float = 0.5,
                 python: str | None = None) -> None:
        self.jobs = default_jobs() if jobs is None else int(jobs)
        if self.jobs < 1:
            raise TaskRLError(f"--jobs must be at least 1, got {self.jobs}")
        self.poll_interval = poll_interval
        self.python = python or sys.executable
        self._order: list[str] = []
        self._results: dict[str, TrialResult] = {}
        self._pending: deque[TrialResult] = deque()
        self._running: dict[str, _Running] = {}
        self._changed: list[TrialResult] = []
        self._fail_fast = False
        self._stamps: dict[str, tuple[int, int]] = {}
        self._interrupted: int | None = None

    # ---- the SweepBackend protocol ------------------------------------------------------
    def submit(self, trials: Iterable[Trial]) -> None:
        for trial in trials:
            if trial.name in self._results:
                raise TaskRLError(f"trial {trial.name!r} submitted twice; give trials unique names")
            result = TrialResult(trial)
            self._order.append(trial.name)
            self._results[trial.name] = result
            self._pending.append(result)
        self._start_queued()

    def poll(self) -> SweepProgress:
        self._reap()
        if self._fail_fast and any(r.state is TrialState.FAILED for r in self._results.values()):
            self.cancel()  # start nothing new after a failure
        else:
            self._start_queued()
        for run in self._running.values():
            self._refresh(run.result)
        return self._progress()

    def interrupt(self, signum: int) -> None:
        """Pass a stop signal on to the running trials (:meth:`SweepBackend.interrupt`)."""
        self._interrupted = signum
        stop_pending(self._pending, self._changed)
        self._pending.clear()
        for run in self._running.values():
            if run.proc.poll() is None:
                run.proc.send_signal(signum)

    def cancel(self) -> None:
        while self._pending:
            r = self._pending.popleft()
            r.state, r.error = TrialState.FAILED, "cancelled before it started"
            self._changed.append(r)
        for run in self._running.values():
            if run.proc.poll() is None:
                run.proc.terminate()
        deadline = time.time() + 10
        for run in self._running.values():
            try:
                run.proc.wait(timeout=max(0.1, deadline - time.time()))
            except subprocess.TimeoutExpired:
                run.proc.kill()
                run.proc.wait()
        self._reap(cancelled=True)

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        if self._running or self._pending:
            self.cancel()

    # ---- internals ----------------------------------------------------------------------
    def _start_queued(self) -> None:
        while self._pending and len(self._running) < self.jobs and self._interrupted is None:
            r = self._pending.popleft()
            trial = r.trial
            trial.run_dir.parent.mkdir(parents=True, exist_ok=True)
            log = None
            if trial.log is not None:
                trial.log.parent.mkdir(parents=True, exist_ok=True)
                log = open(trial.log, "a")  # noqa: SIM115 — closed when reaped; a resume appends
            try:
                proc = subprocess.Popen(
                    trial.argv(self.python), stdin=subprocess.DEVNULL,
                    stdout=log if log is not None else subprocess.DEVNULL,
                    stderr=subprocess.STDOUT if log is not None else None,
                    env={**os.environ, "PYTHONUNBUFFERED": "1"},
                    preexec_fn=die_with_parent,  # noqa: PLW1509 - no orphan trial
                    # its own session: a Ctrl-C at the terminal reaches the driver only, which
                    # passes it on once (interrupt), so the trial checkpoints instead of dying
                    start_new_session=True,
                )
            except OSError as exc:
                if log is not None:
                    log.close()
                r.state, r.error = TrialState.FAILED, f"could not start: {exc}"
                self._changed.append(r)
                continue
            r.state, r.attempts = TrialState.RUNNING, r.attempts + 1
            self._running[trial.name] = _Running(r, proc, time.time(), log)
            self._changed.append(r)

    def _reap(self, cancelled: bool = False) -> None:
        for name, run in list(self._running.items()):
            code = run.proc.poll()
            if code is None:
                continue
            del self._running[name]
            if run.log is not None:
                run.log.close()
            r = run.result
            r.returncode, r.wall_s = code, time.time() - run.t0
            self._refresh(r)
            if code == 0:
                r.state = TrialState.DONE
            elif stopped_by_signal(code, self._interrupted):
                r.state, r.error = TrialState.STOPPED, stopped_note(code)
            else:
                r.state = TrialState.FAILED
                where = f"see {r.trial.log}" if r.trial.log is not None else "see stderr above"
                r.error = ("cancelled" if cancelled else f"exit code {code}") + f"; {where}"
            self._changed.append(r)

    def _refresh(self, r: TrialResult) -> None:
        """Re-read a trial's last env steps / eval return when its metrics.jsonl changed."""
        try:
            st = (r.trial.run_dir / "metrics.jsonl").stat()
        except OSError:
            return
        stamp = (st.st_mtime_ns, st.st_size)
        if self._stamps.get(r.trial.name) != stamp:
            self._stamps[r.trial.name] = stamp
            r.env_steps, r.eval_return = latest_metrics(r.trial.run_dir)

