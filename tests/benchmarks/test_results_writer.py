"""The benchmarks' results writer (benchmarks/_results.py) and that every script uses it."""

from __future__ import annotations

import json
import re
import sys
from pathlib import Path

import numpy as np
import pytest

BENCH = Path(__file__).resolve().parents[2] / "benchmarks"
sys.path.insert(0, str(BENCH))

import _results


def test_writes_payload_and_meta(tmp_path: Path) -> None:
    rec = _results.Recorder("demo", out_dir=tmp_path, argv=["benchmarks/demo.py", "--n", "2"])
    body = _results.md_table(("config", "steps/s"), [("a", 1234.5678), ("b", None)])
    json_path, md_path = rec.write({"speed": np.float64(2.5), "curve": np.arange(3)}, body)
    res = json.loads(json_path.read_text())
    assert res["speed"] == 2.5 and res["curve"] == [0, 1, 2]
    meta = res["meta"]
    assert meta["command"] == "python benchmarks/demo.py --n 2"
    assert meta["machine"]["cores"] >= 1 and meta["machine"]["cpu"]
    assert len(meta["load_average_before"]) == 3 and len(meta["load_average_after"]) == 3
    assert meta["packages"]["numpy"] == np.__version__
    assert meta["wall_clock_s"] >= 0
    md = md_path.read_text()
    assert md.startswith("# demo\n\n| config | steps/s |\n|---|---|\n| a | 1234.568 |\n| b | — |")
    assert "`python benchmarks/demo.py --n 2`" in md and "load average" in md


def test_meta_key_is_reserved(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="reserved"):
        _results.Recorder("x", out_dir=tmp_path).write({"meta": 1})


def test_every_benchmark_script_writes_through_the_writer() -> None:
    """No benchmark writes its own results JSON / markdown or parses metrics.jsonl by hand."""
    scripts = [p for p in BENCH.glob("*.py") if not p.name.startswith("_")]
    assert scripts
    for path in scripts:
        src = path.read_text()
        if "results/" not in src and "RESULTS" not in src:
            continue  # a tool that writes no benchmarks/results files (e.g. a diagnostic)
        assert "_results" in src, f"{path.name} does not use benchmarks/_results.py"
        assert not re.search(r"write_text\(json\.dumps\((res|out)\b", src), (
            f"{path.name} writes its own results JSON")
        assert not re.search(r"\.md\"\)\.write_text", src), f"{path.name} writes its own .md"
        assert '"metrics.jsonl").read_text' not in src, f"{path.name} parses metrics.jsonl"


def test_rewrite_markdown_keeps_the_meta_table(tmp_path: Path) -> None:
    rec = _results.Recorder("again", out_dir=tmp_path, argv=["benchmarks/again.py"])
    json_path, md_path = rec.write({"n": 3}, "n = 3")
    first = md_path.read_text()
    md_path.unlink()
    _results.rewrite_markdown(json_path, lambda res: f"n = {res['n']}")
    assert md_path.read_text() == first


def test_a_checkout_that_moved_during_the_run_is_recorded(tmp_path: Path, monkeypatch) -> None:
    commits = iter(["aaaa", "bbbb", "bbbb"])
    monkeypatch.setattr(_results, "git_commit", lambda: next(commits))
    rec = _results.Recorder("demo", out_dir=tmp_path)  # reads "aaaa" at the start
    meta = json.loads(rec.write({"x": 1})[0].read_text())["meta"]
    assert meta["git_commit"] == "bbbb" and meta["git_commit_at_start"] == "aaaa"
