"""One writer per run directory: an OS file lock held for the life of a training process.

``taskrl train`` and ``taskrl resume`` (and a sweep driver for the run dirs it mirrors) take an
exclusive ``flock`` on ``RUN_DIR/.lock`` before they write anything and keep it until they
exit. A second writer (a re-submitted cluster job, a retried trial, a second terminal) finds it
taken and stops at once with a one-line error naming the holder's pid and host. The lock is the
kernel's, not the file's existence: it dies with its process however that process ends
(``kill -9`` included), so a stale ``.lock`` file never blocks anyone. Read-only commands
(``eval``, ``report``, ...) never take it.

``flock`` is per open file (not per process, unlike ``fcntl`` record locks), so opening the
same run twice in one process is refused too; on NFS, Linux maps it to a record lock that the
server arbitrates across clients.
"""

from __future__ import annotations

import fcntl
import json
import os
import socket
import sys
import time
from pathlib import Path
from typing import IO, Self

from taskrl.errors import TaskRLError

LOCK_NAME = ".lock"
"""The lock file inside a run directory (never synced, copied or reported as a result)."""


class RunInUseError(TaskRLError):
    """Another live process holds the run directory's lock."""


def _holder(path: Path) -> dict:
    """What the lock's holder wrote about itself (empty while it is still writing)."""
    try:
        info = json.loads(path.read_text() or "{}")
    except (OSError, ValueError):
        return {}
    return info if isinstance(info, dict) else {}


class RunLock:
    """The exclusive lock of one run directory (module docstring); a context manager.

    ``acquire`` creates the directory if needed, takes the lock without waiting and records the
    holder (pid, host, start time, command line) in the lock file; ``release`` drops it. A lock
    that is taken is a one-line :class:`RunInUseError`."""

    def __init__(self, run_dir: str | os.PathLike[str]) -> None:
        self.run_dir = Path(run_dir)
        self.path = self.run_dir / LOCK_NAME
        self._file: IO[str] | None = None

    @property
    def held(self) -> bool:
        return self._file is not None

    def acquire(self) -> Self:
        if self._file is not None:
            return self
        self.run_dir.mkdir(parents=True, exist_ok=True)
        f = open(self.path, "a+")  # noqa: SIM115 - held open for the life of the lock
        try:
            fcntl.flock(f.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            f.close()
            info = _holder(self.path)
            who = (f"pid {info.get('pid', '?')} on host {info.get('host', '?')}"
                   + (f" (since {info['started']})" if info.get("started") else ""))
            raise RunInUseError(
                f"{self.run_dir} is in use: {who} is writing it; one run dir takes one writer — "
                f"wait for it to end, or stop it (`kill -TERM {info.get('pid', 'PID')}` on "
                f"{info.get('host', 'its host')} checkpoints it) and then `taskrl resume "
                f"{self.run_dir}`") from None
        except OSError as exc:
            f.close()
            raise TaskRLError(f"cannot lock {self.path}: {exc.strerror or exc}; check the file "
                              "system supports locks (flock) and the directory is writable"
                              ) from None
        f.seek(0)
        f.truncate()
        f.write(json.dumps({"pid": os.getpid(), "host": socket.gethostname(),
                            "started": time.strftime("%Y-%m-%d %H:%M:%S"),
                            "command": " ".join(sys.argv)[:500]}))
        f.flush()
        self._file = f
        return self

    def release(self) -> None:
        if self._file is None:
            return
        f, self._file = self._file, None
        try:
            fcntl.flock(f.fileno(), fcntl.LOCK_UN)
        finally:
            f.close()

    def __enter__(self) -> Self:
        return self.acquire()

    def __exit__(self, *exc: object) -> None:
        self.release()

    def __del__(self) -> None:  # a Run dropped without close(): the lock goes with it
        self.release()
