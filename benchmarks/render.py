"""Render the pages that quote measured numbers from the results files the benchmarks wrote.

    python benchmarks/render.py            # writes README.md and BENCHMARKS.md
    python benchmarks/render.py --check    # exit 1 (naming the page) if a page is stale

Each page has a source under ``docs/pages/`` (``README.md.in``, ``BENCHMARKS.md.in``): the
prose is hand-written, and every measured number or results table is a field the renderer
fills from ``benchmarks/results/*.json``, so a number cannot drift from its file:

- ``{{NAME:path.to.value}}`` / ``{{NAME:path.to.value|FORMAT}}``: one value of
  ``results/NAME.json``; ``path`` is dot-separated keys (list indices as numbers); ``FORMAT`` a
  Python format spec (``.2f``, ``+.1f``, ``.0%``); ``|ratio`` writes ``2.23×``, ``|min`` a
  number of seconds as minutes (``19 min``, ``4.4 min``). A negative number is written with the
  minus sign U+2212, as the prose has it.
- ``{{table:NAME}}``: the body of ``results/NAME.md`` (the table the benchmark wrote beside its
  JSON, without its meta block), then one line with the run's command, date, commit and wall
  clock from the JSON's ``meta``.
- ``{{meta:NAME}}``: just that line.

A field naming a file or a value that does not exist stops the render with the field's line.
``tests/test_rendered_pages.py`` fails when a committed page differs from a fresh render.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _results import RESULTS_DIR as RESULTS

ROOT = Path(__file__).resolve().parents[1]
SOURCES = ROOT / "docs" / "pages"
PAGES = ("README.md", "BENCHMARKS.md")
FIELD = re.compile(r"\{\{\s*([^{}]+?)\s*\}\}")


class RenderError(Exception):
    """A field that names a missing file or value (the message names the page and line)."""


def _load(name: str, cache: dict[str, Any]) -> dict[str, Any]:
    if name not in cache:
        path = RESULTS / f"{name}.json"
        if not path.exists():
            raise RenderError(f"no results file benchmarks/results/{name}.json")
        cache[name] = json.loads(path.read_text())
    return cache[name]


def lookup(data: Any, path: str) -> Any:
    """``data`` at the dot-separated ``path`` (keys; numbers index lists)."""
    node = data
    for part in path.split("."):
        if isinstance(node, list):
            try:
                node = node[int(part)]
            except (ValueError, IndexError):
                raise RenderError(f"no item {part!r} in a list of {len(node)}") from None
        elif isinstance(node, dict) and part in node:
            node = node[part]
        else:
            keys = ", ".join(list(node)[:12]) if isinstance(node, dict) else type(node).__name__
            raise RenderError(f"no key {part!r} (there: {keys})")
    return node


MINUS = "\u2212"
"""A negative number's sign as typeset (U+2212 MINUS SIGN), as the hand-written prose has it."""


def format_value(value: Any, spec: str | None) -> str:
    if spec == "ratio":
        return f"{value:.2f}×"
    if spec == "min":  # seconds as minutes: "19 min", "4.4 min"
        minutes = value / 60
        return f"{minutes:.0f} min" if minutes >= 10 else f"{minutes:.1f} min"
    if spec:
        text = format(value, spec)
    elif isinstance(value, float):
        text = f"{value:.3g}"
    else:
        return str(value)
    return MINUS + text[1:] if isinstance(value, (int, float)) and text.startswith("-") else text


def meta_line(data: dict[str, Any]) -> str:
    meta = data.get("meta", {})
    commit = (meta.get("git_commit") or "")[:7] or "—"
    wall = meta.get("wall_clock_s")
    took = f", {wall / 60:.0f} min" if isinstance(wall, (int, float)) and wall >= 60 else (
        f", {wall:.0f} s" if isinstance(wall, (int, float)) else "")
    return (f"_`{meta.get('command', '?')}` — {str(meta.get('date', '?'))[:10]}, commit "
            f"{commit}{took}_")


def table_body(name: str) -> str:
    """The body of ``results/NAME.md``: without its ``# NAME`` title and its meta table."""
    path = RESULTS / f"{name}.md"
    if not path.exists():
        raise RenderError(f"no results table benchmarks/results/{name}.md")
    text = path.read_text()
    text = re.sub(r"\A# [^\n]*\n+", "", text)
    text = re.split(r"\n\| run \|  \|\n", text)[0]
    return text.strip()


def render_field(expr: str, cache: dict[str, Any]) -> str:
    head, _, rest = expr.partition(":")
    if head == "table":
        return f"{table_body(rest)}\n\n{meta_line(_load(rest, cache))}"
    if head == "meta":
        return meta_line(_load(rest, cache))
    path, _, spec = rest.partition("|")
    return format_value(lookup(_load(head, cache), path.strip()), spec.strip() or None)


def render(source: str, page: str = "page") -> str:
    cache: dict[str, Any] = {}
    out = []
    for lineno, line in enumerate(source.splitlines(keepends=True), 1):
        try:
            out.append(FIELD.sub(lambda m: render_field(m.group(1), cache), line))
        except (RenderError, TypeError, ValueError) as exc:
            raise RenderError(f"{page} line {lineno}: {exc}") from None
    return "".join(out)


def rendered_pages() -> dict[Path, str]:
    """Each page's fresh render, keyed by the page's path."""
    return {ROOT / page: render((SOURCES / f"{page}.in").read_text(), f"docs/pages/{page}.in")
            for page in PAGES}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--check", action="store_true", help="only compare; exit 1 if a page is stale")
    args = p.parse_args(argv)
    try:
        pages = rendered_pages()
    except RenderError as exc:
        print(f"render: {exc}", file=sys.stderr)
        return 2
    stale = [path for path, text in pages.items() if path.read_text() != text]
    if args.check:
        for path in stale:
            print(f"render: {path.name} differs from its render of docs/pages/{path.name}.in; "
                  "run python benchmarks/render.py", file=sys.stderr)
        return 1 if stale else 0
    for path, text in pages.items():
        path.write_text(text)
    print(f"rendered {', '.join(p.name for p in pages)}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
