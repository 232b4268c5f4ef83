"""Where the read-only commands write, and the rule that they never replace a file silently.

``taskrl eval``, ``report``, ``transfer``, ``skills``, ``fidelity`` and ``value-error`` write
under :data:`RESULTS_DIR` of the current directory (never into a run directory) unless
``--out`` says where. The default folder is named after the run (or sweep) *and* a hash of
its full path, ``taskrl-results/<name>-<8 hex>/``, so ``seed0`` of two sweeps, or two
sweeps both called ``sweep``, never share one. A file that is already there is replaced only
with ``--force``.
"""

from __future__ import annotations

import hashlib
from collections.abc import Iterable, Sequence
from pathlib import Path

from taskrl.errors import TaskRLError

RESULTS_DIR = Path("taskrl-results")
"""The read-only commands' default root, under the current directory."""


def output_name(paths: Sequence[str | Path]) -> str:
    """``<name of the first path>[+N]-<8 hex of the resolved paths>``: readable, and distinct
    for distinct (sets of) directories."""
    resolved = [str(Path(p).resolve()) for p in paths]
    if not resolved:
        raise TaskRLError("no run directories given")
    digest = hashlib.sha1("\0".join(resolved).encode()).hexdigest()[:8]
    more = f"+{len(resolved) - 1}" if len(resolved) > 1 else ""
    return f"{Path(resolved[0]).name}{more}-{digest}"


def default_out(paths: Sequence[str | Path], kind: str | None = None) -> Path:
    """The default output folder of a command on ``paths``: ``taskrl-results/<output_name>``
    (``kind``, e.g. ``report``, adds a folder level in between)."""
    base = RESULTS_DIR / kind if kind else RESULTS_DIR
    return base / output_name(paths)


def refuse_overwrite(paths: Iterable[str | Path], force: bool, command: str) -> None:
    """A one-line :class:`TaskRLError` if any of ``paths`` exists and ``force`` is not set."""
    if force:
        return
    existing = [Path(p) for p in paths if Path(p).exists()]
    if existing:
        more = f" (and {len(existing) - 1} more)" if len(existing) > 1 else ""
        raise TaskRLError(f"{existing[0]}{more} already exists from an earlier `{command}`; "
                          "pass --force to replace it, or --out to write elsewhere")
