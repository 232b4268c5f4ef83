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
