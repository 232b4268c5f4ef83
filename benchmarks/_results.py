"""The one results writer of the benchmarks: ``benchmarks/results/<name>.json`` and ``<name>.md``.

Every file carries, besides the benchmark's own payload, the facts needed to read a number:
the command line, the date, how long the invocation took, the machine (CPU model, cores,
memory), the load average before and after, the package versions and the git commit.

    from _results import Recorder          # at the top of main(): records start time and load
    rec = Recorder("my_bench")
    ...measure...
    rec.write(payload, markdown_body)      # -> results/my_bench.json, results/my_bench.md

``write_results(name, payload, body)`` does the same in one call, with the start time and load
taken when this module was imported (benchmarks import it before they measure).

The JSON is the payload's keys at the top level (what README / BENCHMARKS.md and other
scripts read) plus one ``"meta"`` key; the markdown is the benchmark's body (use
:func:`md_table` for a table) followed by a short table of the same meta facts.
"""

from __future__ import annotations

import json
import os
import platform
import shlex
import subprocess
import sys
import time
from collections.abc import Callable, Iterable, Sequence
from importlib import metadata
from pathlib import Path
from typing import Any

RESULTS_DIR = Path(__file__).resolve().parent / "results"
PACKAGES = ("taskrl", "jax", "jaxlib", "flax", "optax", "numpy", "gymnasium", "mujoco",
            "metaworld", "torch", "stable-baselines3")
"""Versions recorded in every results file (packages not installed are left out)."""

_IMPORTED_AT = time.time()
_IMPORT_LOAD = [round(x, 2) for x in os.getloadavg()]


def load_average() -> list[float]:
    """1, 5 and 15 minute load averages."""
    return [round(x, 2) for x in os.getloadavg()]


def machine() -> dict[str, Any]:
    """CPU model, logical cores (all, and usable by this process), memory, OS, Python."""
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith(("model name", "hardware", "cpu model")):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    mem_gib = None
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemTotal:"):
                mem_gib = round(int(line.split()[1]) / 2**20, 1)
                break
    except OSError:
        pass
    usable = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return {"cpu": cpu, "cores": os.cpu_count(), "cores_usable": usable, "memory_gib": mem_gib,
            "os": platform.platform(), "python": platform.python_version()}


def package_versions(packages: Iterable[str] = PACKAGES) -> dict[str, str]:
    out = {}
    for name in packages:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            continue
    return out


def git_commit() -> str | None:
    """``HEAD``'s commit, with ``+dirty`` when tracked files differ from it (None outside git)."""
    root = Path(__file__).resolve().parent.parent
    try:
        head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True,
                              text=True, timeout=10, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"],
                               cwd=root, capture_output=True, text=True, timeout=10,
                               check=False).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None
    return head + ("+dirty" if dirty else "")


def command_line(argv: Sequence[str] | None = None) -> str:
    """How this benchmark was invoked, as a shell line (``python benchmarks/x.py --flag``)."""
    argv = list(sys.argv if argv is None else argv)
    if argv and argv[0].endswith(".py"):
        try:
            argv[0] = str(Path(argv[0]).resolve().relative_to(Path.cwd()))
        except ValueError:
            pass
    return shlex.join(["python", *argv])


def md_table(headers: Sequence[str], rows: Iterable[Sequence[Any]]) -> str:
    """A markdown table; floats are written with 3 significant decimals unless pre-formatted."""
    def cell(x: Any) -> str:
        if isinstance(x, float):
            return f"{x:.3f}"
        return "—" if x is None else str(x)

    lines = ["| " + " | ".join(headers) + " |", "|" + "---|" * len(headers)]
    lines += ["| " + " | ".join(cell(x) for x in row) + " |" for row in rows]
    return "\n".join(lines)


class Recorder:
    """Start of a benchmark invocation: its command line, start time and load average."""

    def __init__(self, name: str, out_dir: Path = RESULTS_DIR,
                 argv: Sequence[str] | None = None, packages: Iterable[str] = PACKAGES) -> None:
        self.name = name
        self.out_dir = Path(out_dir)
        self.command = command_line(argv)
        self.packages = tuple(packages)
        self.started_at = time.time()
        self.load_before = load_average()
        self.commit_at_start = git_commit()

    def meta(self) -> dict[str, Any]:
        commit = git_commit()
        moved = {} if commit == self.commit_at_start else {"git_commit_at_start":
                                                            self.commit_at_start}
        return {
            "command": self.command,
            "date": time.strftime("%Y-%m-%dT%H:%M:%S%z", time.localtime(self.started_at)),
            "wall_clock_s": round(time.time() - self.started_at, 1),
            "machine": machine(),
            "load_average_before": self.load_before,
            "load_average_after": load_average(),
            "packages": package_versions(self.packages),
            "git_commit": commit,  # read when the results are written
            **moved,  # the start's, where the checkout changed while the benchmark ran
        }

    def write(self, payload: dict[str, Any], markdown: str | Sequence[str] = "",
              name: str | None = None) -> tuple[Path, Path]:
        """Write ``<name>.json`` (payload + ``meta``) and ``<name>.md`` (body + meta table)."""
        name = name or self.name
        meta = self.meta()
        if "meta" in payload:
            raise ValueError("the payload's key 'meta' is reserved for the results writer")
        body = markdown if isinstance(markdown, str) else "\n".join(markdown)
        self.out_dir.mkdir(parents=True, exist_ok=True)
        json_path, md_path = self.out_dir / f"{name}.json", self.out_dir / f"{name}.md"
        json_path.write_text(json.dumps({**payload, "meta": meta}, indent=2, default=_jsonable)
                             + "\n")
        md_path.write_text(markdown_of(name, body, meta))
        print(f"wrote {json_path} and {md_path.name}", file=sys.stderr)
        return json_path, md_path


def meta_markdown(meta: dict[str, Any]) -> str:
    m = meta["machine"]
    mem = f", {m['memory_gib']} GiB memory" if m.get("memory_gib") else ""
    pkgs = ", ".join(f"{k} {v}" for k, v in meta["packages"].items())
    rows = [
        ("command", f"`{meta['command']}`"),
        ("date", meta["date"]),
        ("wall clock", f"{meta['wall_clock_s']:.0f} s"),
        ("machine", f"{m['cpu']}, {m['cores']} cores ({m['cores_usable']} usable){mem}"),
        ("load average (1/5/15 min)",
         f"before {_load(meta['load_average_before'])}, after {_load(meta['load_average_after'])}"),
        ("packages", pkgs),
        ("git commit", meta.get("git_commit") or "—"),
    ]
    return md_table(("run", ""), rows)


def _load(x: Sequence[float]) -> str:
    return " / ".join(f"{v:.2f}" for v in x)


def _jsonable(x: Any) -> Any:
    """numpy scalars / arrays, paths and tuples-as-keys fallbacks for ``json.dumps``."""
    if hasattr(x, "tolist"):
        return x.tolist()
    if isinstance(x, Path):
        return str(x)
    raise TypeError(f"{type(x).__name__} is not JSON serialisable")


def markdown_of(name: str, body: str, meta: dict[str, Any] | None) -> str:
    """The markdown file: ``# name``, the benchmark's body, the meta table (when known)."""
    tail = f"\n{meta_markdown(meta)}\n" if meta else ""
    return f"# {name}\n\n{body.rstrip()}\n{tail}"


def rewrite_markdown(json_path: Path, body: Callable[[dict[str, Any]], str]) -> Path:
    """Regenerate ``<name>.md`` from ``<name>.json`` (no measuring): ``body(payload)`` and the
    recorded meta table."""
    res = json.loads(Path(json_path).read_text())
    md_path = Path(json_path).with_suffix(".md")
    md_path.write_text(markdown_of(md_path.stem, body(res), res.get("meta")))
    return md_path


def previous_results(name: str, out_dir: Path = RESULTS_DIR) -> dict[str, Any] | None:
    """``<name>.json`` as last written, or None where there is none."""
    path = Path(out_dir) / f"{name}.json"
    return json.loads(path.read_text()) if path.exists() else None


def made_by(previous: dict[str, Any]) -> dict[str, Any]:
    """Who trained the runs an earlier results file summarised: its ``summary_of_runs_made_by``
    if it was itself a re-summary, else its own command, date and commit (for a new summary of
    the same runs, which keeps that file's ``wall_clock_s``)."""
    return previous.get("summary_of_runs_made_by") or {
        k: previous.get("meta", {}).get(k) for k in ("command", "date", "git_commit")}


def marked_kept(entries: dict[str, dict[str, Any]], origin: Any) -> dict[str, dict[str, Any]]:
    """Entries of an earlier results file that stand in for run dirs not on this machine (run
    dirs are not in git): copies marked ``kept_from`` — the mark they already carry if they were
    kept before, else ``origin`` (the file's date, commit, ...)."""
    return {k: {**v, "kept_from": v.get("kept_from", origin)} for k, v in entries.items()}


def write_results(name: str, payload: dict[str, Any], markdown: str | Sequence[str] = "",
                  out_dir: Path = RESULTS_DIR) -> tuple[Path, Path]:
    """:meth:`Recorder.write` with the start time and load of when this module was imported."""
    rec = Recorder(name, out_dir)
    rec.started_at, rec.load_before = _IMPORTED_AT, _IMPORT_LOAD
    return rec.write(payload, markdown)
