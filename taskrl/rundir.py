"""Reading a run directory's files: the validated ``config.yaml`` and the append-only logs
(``metrics.jsonl``, ``eval/evals.jsonl``), torn last lines left out. The layer below
:mod:`taskrl.run` (which writes them) that readers such as :mod:`taskrl.report` and the
trainers that load another run (HiPPO's ``skills_from``) use without importing the run."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import yaml

from taskrl.atomic import write_atomic
from taskrl.config import RunConfig
from taskrl.errors import TaskRLError


def read_jsonl(path: Path) -> tuple[list[dict[str, Any]], bool]:
    """The rows of an append-only log, and whether its last line is torn.

    Every row is written as one line ending in a newline; text after the last newline is
    what a kill during an append leaves (a torn write) and is ignored. A damaged line before
    it is a one-line :class:`TaskRLError`."""
    if not path.exists():
        return [], False
    text = path.read_bytes().decode("utf-8", errors="replace")
    *lines, tail = text.split("\n")
    rows: list[dict[str, Any]] = []
    for n, line in enumerate(lines, 1):
        if not line.strip():
            continue
        try:
            row = json.loads(line)
        except ValueError:
            row = None
        if not isinstance(row, dict) or not isinstance(row.get("env_steps"), int):
            raise TaskRLError(f"{path} line {n} is damaged (not a JSON row with env_steps); "
                              "delete that line or restore the file")
        rows.append(row)
    return rows, bool(tail.strip())


def write_jsonl(path: Path, rows: list[dict[str, Any]]) -> None:
    """Replace ``path`` by ``rows`` atomically (temporary file, fsync, rename)."""
    write_atomic(path, "".join(json.dumps(r) + "\n" for r in rows))


def read_metrics(run_dir: Path) -> list[dict[str, Any]]:
    """The rows of ``metrics.jsonl`` (a torn last line, from a kill mid-write, left out)."""
    return read_jsonl(Path(run_dir) / "metrics.jsonl")[0]


def load_config(run_dir: Path) -> RunConfig:
    """The validated config of ``run_dir``; a missing or damaged ``config.yaml`` is a one-line
    :class:`TaskRLError`."""
    run_dir = Path(run_dir)
    path = run_dir / "config.yaml"
    if not run_dir.is_dir() or not path.is_file():
        raise TaskRLError(f"{run_dir} is not a run directory (no config.yaml)")
    try:
        raw = yaml.safe_load(path.read_bytes().decode("utf-8"))
    except (yaml.YAMLError, UnicodeDecodeError) as exc:
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise TaskRLError(f"{path} is damaged ({first}); restore it or start a new run") from None
    try:
        return RunConfig.from_dict(raw).validate()
    except TaskRLError as exc:
        raise TaskRLError(f"{path} is damaged: {exc}") from None
