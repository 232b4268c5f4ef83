"""README.md and BENCHMARKS.md are their render from docs/pages/*.in and benchmarks/results/
(benchmarks/render.py): a number on a page cannot drift from the results file it quotes."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

import render


@pytest.mark.parametrize("page", render.PAGES)
def test_committed_page_equals_a_fresh_render(page):
    fresh = render.rendered_pages()[render.ROOT / page]
    assert (render.ROOT / page).read_text() == fresh, (
        f"{page} differs from its render: edit docs/pages/{page}.in, then run "
        "python benchmarks/render.py")


def test_fields_fill_from_results_and_name_what_is_missing(tmp_path, monkeypatch):
    monkeypatch.setattr(render, "RESULTS", tmp_path)
    (tmp_path / "b.json").write_text(json.dumps({"x": {"y": [1.23456, 2]}, "meta": {
        "command": "python benchmarks/b.py", "date": "2026-12-24T01:02:03", "git_commit": "abcdef0123",
        "wall_clock_s": 125}}))
    (tmp_path / "b.md").write_text("# b\n\n| a |\n|---|\n| 1 |\n\n| run |  |\n|---|---|\n| x | y |\n")
    text = render.render("v {{b:x.y.0|.2f}} n {{b:x.y.1}} r {{b:x.y.0|ratio}}\n{{table:b}}\n")
    assert text.startswith("v 1.23 n 2 r 1.23×\n| a |\n|---|\n| 1 |\n\n")
    assert "_`python benchmarks/b.py` — 2026-12-24, commit abcdef0, 2 min_" in text
    assert "| run |" not in text
    (tmp_path / "c.json").write_text(json.dumps({"neg": -0.5, "exp": 5e-06, "s": [1130, 264]}))
    assert render.render("{{c:neg|+.1f}} {{c:neg}} {{c:exp|.0e}} {{c:s.0|min}} {{c:s.1|min}}"
                         ) == "\u22120.5 \u22120.5 5e-06 19 min 4.4 min"
    for bad, why in [("{{nofile:x}}", "no results file benchmarks/results/nofile.json"),
                     ("{{b:x.z}}", "no key 'z'"), ("{{b:x.y.5}}", "no item '5'"),
                     ("{{table:nomd}}", "no results")]:
        with pytest.raises(render.RenderError, match=why) as e:
            render.render(f"ok\n{bad}\n", "page.md.in")
        assert "page.md.in line 2" in str(e.value)


def test_wildcards_slices_and_reducers(tmp_path, monkeypatch):
    monkeypatch.setattr(render, "RESULTS", tmp_path)
    runs = [{"final": 1.0, "wall": 600, "ckpt": [{"r": 0.0}, {"r": 2.0}, {"r": 4.0}]},
            {"final": 3.0, "wall": 1800, "ckpt": [{"r": 1.0}, {"r": 5.0}, {"r": 9.0}]}]
    (tmp_path / "r.json").write_text(json.dumps({"runs": runs, "by": {"a": -2, "b": 6},
                                                  "curve": [1, 2, 3, 4, 5, 6, 7]}))

    def field(expr):
        return render.render("{{r:" + expr + "}}")

    assert field("runs.*.final|mean|.2f") == "2.00"
    assert field("runs.*.final|std|.2f") == "1.00"  # population: sqrt(((1-2)^2 + (3-2)^2) / 2)
    assert field("runs.*.ckpt.*.r|mean|.2f") == "3.50"  # flattened: 21 / 6
    assert field("runs.*.ckpt.1:.r|mean|.2f") == "5.00"  # after the first: (2+4+5+9) / 4
    assert field("runs.*.ckpt.*.r|mean_each|std|.2f") == "1.50"  # per-run means 2 and 5
    assert field("runs.*.ckpt.-1.r|min") == "4" and field("runs.*.ckpt.*.r|max|.0f") == "9"
    assert field("runs.*.ckpt.*.r|last_each|sum|.0f") == "13"
    assert field("runs.*.ckpt.*.r|first_each|last|.0f") == "1"
    assert field("runs.*.ckpt.*.r|len") == "6" and field("curve.-5:|len") == "5"
    assert field("curve.0:3|sum") == "6" and field("curve.2:-2|mean|.1f") == "4.0"
    assert field("by.*|min|+.0f") == "\u22122"  # * over a dict's values
    assert field("runs.*.wall|max|min") == "30 min"  # min: a reducer on a list, then minutes
    assert field("runs.0.wall|min") == "10 min"
    for bad, why in [("runs.0.final|mean", "reducer 'mean' on a float, not a list"),
                     ("runs.*.final|median|.2f", "unknown reducer 'median'"),
                     ("runs.*.final|.2f", "unknown reducer '.2f'"),
                     ("runs.*.final", "a list of 2 needs a reducer"),
                     ("curve.9:|mean", "reducer 'mean' on an empty list"),
                     ("runs.*.ckpt|mean", "reducer 'mean' on a list holding dict")]:
        with pytest.raises(render.RenderError, match=why):
            field(bad)


def test_a_new_summary_of_earlier_runs_names_the_invocation_that_made_them():
    data = {"wall_clock_s": 1500.0,
            "summary_of_runs_made_by": {"command": "python benchmarks/g.py --name g",
                                        "date": "2026-12-20T10:00:00", "git_commit": "1234567abc"},
            "meta": {"command": "python benchmarks/g.py --name g", "date": "2026-12-24T11:00:00",
                     "git_commit": "89abcdef00", "wall_clock_s": 2.0}}
    assert render.meta_line(data) == (
        "_`python benchmarks/g.py --name g` — 2026-12-20, commit 1234567, 25 min; summarised "
        "anew 2026-12-24, commit 89abcde_")


def test_a_summary_of_runs_other_invocations_trained_gives_no_wall_clock():
    data = {"wall_clock_s": None, "runs_trained_elsewhere": True,
            "meta": {"command": "python benchmarks/g.py --name h", "date": "2026-12-24T11:00:00",
                     "git_commit": "89abcdef00", "wall_clock_s": 2.0}}
    assert render.meta_line(data) == (
        "_`python benchmarks/g.py --name h` — 2026-12-24, commit 89abcde; a summary of runs "
        "trained by other invocations_")
