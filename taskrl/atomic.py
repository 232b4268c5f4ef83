"""Atomic file replacement: a reader (or a run killed mid-write) sees the old file or the whole
new one, never a part. Every file taskrl rewrites in place goes through :func:`write_atomic`:
checkpoints, ``metrics.jsonl`` rewrites, ``config.yaml``, sweep manifests, synced run files and
the on-disk caches."""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import BinaryIO

TMP_SUFFIX = ".tmp"
"""Every temporary file ends so (``<name>.<random>.tmp`` next to the target): listings that
look for complete files (checkpoints, run-dir syncs) skip them."""


def process_umask() -> int:
    """This process's umask, read without changing it (Linux: /proc/self/status); elsewhere
    set and restored at once."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("Umask:"):
                return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def write_atomic(path: str | os.PathLike[str],
                 content: bytes | str | Callable[[BinaryIO], None], *,
                 fsync: bool = True) -> None:
    """Replace ``path`` by ``content`` atomically: write a uniquely named temporary file in the
    same directory (so concurrent writers never share one), flush and fsync it, then
    ``os.replace`` it over ``path``. ``content`` is bytes, text (UTF-8) or a function that
    writes to the open binary file (e.g. ``lambda f: np.savez(f, **arrays)``). The file gets
    the mode a plain ``open`` would give it (0666 less the process umask: 0644 by default).
    Creates the parent directory; on any error the temporary file is removed and the error
    raised."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name + ".", suffix=TMP_SUFFIX)
    try:
        # mkstemp makes the file 0600; give it what open() would (0666 less the umask), so a
        # group sharing runs on a cluster can read them
        os.fchmod(fd, 0o666 & ~process_umask())
        with os.fdopen(fd, "wb") as f:
            if callable(content):
                content(f)
            else:
                f.write(content.encode() if isinstance(content, str) else content)
            if fsync:
                f.flush()
                os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
