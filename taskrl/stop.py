"""Graceful stop: SIGTERM, SIGINT and SIGUSR1 end a run at its next loop boundary, checkpointed.

What Slurm (``scancel``, ``--signal=USR1@T`` before the time limit), Kubernetes, ``timeout`` and
Ctrl-C send is turned into a request that the training loop honours after the loop it is in:
it writes a checkpoint and raises :class:`RunStopped`; the CLI then exits with
:data:`EXIT_STOPPED` and prints the ``taskrl resume`` command. The resumed run is bit for bit the
run that was never stopped.

A *second* signal exits at once (the default action of that signal), except within
:data:`DUPLICATE_WINDOW_S` of the first: one stop is often delivered twice (Slurm and a
terminal signal every process of a job or process group, and a sweep driver forwards the
signal to its trials as well).
"""

from __future__ import annotations

import os
import signal
import threading
import time
from types import FrameType
from typing import Self

STOP_SIGNALS = (signal.SIGTERM, signal.SIGINT, signal.SIGUSR1)
EXIT_STOPPED = 75
"""Exit status of a run or sweep stopped by a signal after its checkpoint (sysexits'
EX_TEMPFAIL: "try again later" — with ``taskrl resume`` / ``taskrl sweep --resume``)."""
DUPLICATE_WINDOW_S = 5.0


class RunStopped(Exception):
    """A run stopped at a loop boundary on a signal, after writing ``checkpoint``."""

    def __init__(self, run_dir: object, signame: str, env_steps: int, checkpoint: object,
                 resume: str | None = None) -> None:
        self.run_dir, self.signame = run_dir, signame
        self.env_steps, self.checkpoint = env_steps, checkpoint
        resume = resume or f"taskrl resume {run_dir}"
        super().__init__(f"stopped by {signame} at env step {env_steps} after writing "
                         f"{checkpoint}; continue with `{resume}`")


class StopRequest:
    """While active (a context manager, main thread only; elsewhere it does nothing), the stop
    signals set :attr:`signum` instead of killing the process (module docstring)."""

    def __init__(self, signals: tuple[int, ...] = STOP_SIGNALS) -> None:
        self.signals = signals
        self.signum: int | None = None
        self._at = 0.0
        self._old: dict[int, object] = {}

    @property
    def requested(self) -> bool:
        return self.signum is not None

    @property
    def signame(self) -> str:
        return signal.Signals(self.signum).name if self.signum is not None else ""

    def _handle(self, signum: int, frame: FrameType | None) -> None:
        if self.signum is None:
            self.signum, self._at = signum, time.monotonic()
            return
        if time.monotonic() - self._at < DUPLICATE_WINDOW_S:
            return  # the same stop, delivered again
        signal.signal(signum, signal.SIG_DFL)  # the second stop: now, as if never caught
        os.kill(os.getpid(), signum)

    def __enter__(self) -> Self:
        if threading.current_thread() is threading.main_thread():
            for s in self.signals:
                self._old[s] = signal.signal(s, self._handle)
        return self

    def __exit__(self, *exc: object) -> None:
        for s, old in self._old.items():
            signal.signal(s, old)  # type: ignore[arg-type]
        self._old.clear()
