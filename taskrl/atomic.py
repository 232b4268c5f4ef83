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


def write_atomic(path: str | os.PathLike[str],
                 content: bytes | str | Callable[[BinaryIO], None], *,
                 fsync: bool = True) -> None:
    """Replace ``path`` by ``content`` atomically: write a uniquely named temporary file in the
    same directory (so concurrent writers never share one), flush and fsync it, then
    ``os.replace`` it over ``path``. ``content`` is bytes, text (UTF-8) or a function that
    writes to the open binary file (e.g. ``lambda f: np.savez(f, **arrays)``). Creates the
    parent directory; on any error the temporary file is removed and the error raised."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name + ".", suffix=TMP_SUFFIX)
    try:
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
