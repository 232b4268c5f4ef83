"""Where the run analyses (``taskrl fidelity``, ``taskrl value-error``) write: a results
directory outside the run directory, with ``<stem>.json`` and ``<stem>.md`` (and whatever
else the analysis adds), and a one-line error when it cannot."""

from __future__ import annotations

import json
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from taskrl.errors import TaskRLError
from taskrl.outputs import refuse_overwrite


@dataclass
class AnalysisOutput:
    """What an analysis wrote: its JSON and markdown (and figure, where it draws one), the
    markdown text and the result it holds."""

    json_path: Path
    md_path: Path
    markdown: str
    result: dict[str, Any]
    png_path: Path | None = None


def results_dir(run_dir: Path | str, out: Path | str, command: str) -> Path:
    """``out`` as a Path, after checking that it is not ``run_dir`` or inside it (an analysis
    never changes a run directory)."""
    out_dir, run = Path(out).resolve(), Path(run_dir).resolve()
    if out_dir == run or run in out_dir.parents:
        raise TaskRLError(f"--out {out} is inside the run dir {run_dir}; `{command}` never "
                          "writes there: pick another --out")
    return Path(out)


@contextmanager
def writing(out_dir: Path) -> Iterator[None]:
    """Create ``out_dir``; any OSError inside the block becomes a one-line error."""
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        yield
    except OSError as exc:
        raise TaskRLError(f"cannot write to {out_dir}: {exc.strerror or exc}; pass another "
                          "--out") from None


def check_outputs(out_dir: Path, names: Sequence[str], force: bool, command: str) -> None:
    """Refuse (one line) to replace ``out_dir/<name>`` for any of ``names`` without ``force``;
    called before the analysis runs, so nothing is computed in vain."""
    refuse_overwrite([out_dir / n for n in names], force, command)


def write_json_md(out_dir: Path, stem: str, result: dict[str, Any], markdown: str,
                  extra: Callable[[], Any] | None = None) -> tuple[Path, Path, Any]:
    """``out_dir/<stem>.json`` (``result``) and ``<stem>.md`` (``markdown``), then
    ``extra()`` (e.g. a figure) under the same error handling; returns both paths and what
    ``extra`` returned (None without it)."""
    with writing(out_dir):
        json_path, md_path = out_dir / f"{stem}.json", out_dir / f"{stem}.md"
        json_path.write_text(json.dumps(result, indent=1))
        md_path.write_text(markdown)
        made = extra() if extra is not None else None
    return json_path, md_path, made
