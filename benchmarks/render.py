"""Render the pages that quote measured numbers from the results files the benchmarks wrote.

    python benchmarks/render.py            # writes README.md and BENCHMARKS.md
    python benchmarks/render.py --check    # exit 1 (naming the page) if a page is stale

Each page has a source under ``docs/pages/`` (``README.md.in``, ``BENCHMARKS.md.in``): the
prose is hand-written, and every measured number or results table is a field the renderer
fills from ``benchmarks/results/*.json``, so a number cannot drift from its file:

- ``{{NAME:path.to.value}}`` / ``{{NAME:path.to.value|FORMAT}}``: one value of
  ``results/NAME.json``; ``path`` is dot-separated keys (list indices as numbers, ``-1`` the
  last); ``FORMAT`` a Python format spec (``.2f``, ``+.1f``, ``.0%``); ``|ratio`` writes
  ``2.23×``, ``|min`` a number of seconds as minutes (``19 min``, ``4.4 min``). A negative
  number is written with the minus sign U+2212, as the prose has it.
- Lists of values, reduced to one number before the format:
  ``{{parity:pairs.ppo-hopper.runs.*.checkpoints.1:.eval_return|mean|.0f}}``. In a path, ``*``
  takes every item of a list (or every value of a dict) and ``a:b`` a slice of a list (Python's:
  ``1:`` all but the first, ``-5:`` the last five, ``0:3`` the first three); the rest of the path
  applies to each item, so the path gives a list, nested once per ``*`` or slice. Between the
  path and the format come reducers, applied left to right: ``mean``, ``std`` (population, as
  numpy's default), ``min``, ``max``, ``sum``, ``len``, ``first``, ``last``, each over the list
  flattened; ``NAME_each`` (``mean_each``, ``last_each``, ...) reduces each item of the outer list
  on its own and gives the list of results, so ``eval_curves.*.eval_return.-5:|mean_each|std``
  is the spread over seeds of each seed's mean of its last five evaluations. A reducer on a
  value that is not a list, an unknown reducer, and a list left without a reducer stop the
  render. ``min`` is a reducer while the value is a list and the minutes format once it is a
  number: ``{{NAME:runs.*.wall_clock_s|max|min}}`` is the longest run in minutes.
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
import statistics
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


SLICE = re.compile(r"^(-?\d*):(-?\d*)$")


def lookup(data: Any, path: str) -> Any:
    """``data`` at the dot-separated ``path`` (keys; numbers index lists; ``*`` every item and
    ``a:b`` a slice, the rest of the path applied to each item)."""
    return _walk(data, path.split("."))


def _walk(node: Any, parts: list[str]) -> Any:
    if not parts:
        return node
    part, rest = parts[0], parts[1:]
    if part == "*" and isinstance(node, (list, dict)):
        items = list(node.values()) if isinstance(node, dict) else node
        return [_walk(item, rest) for item in items]
    if isinstance(node, list):
        cut = SLICE.match(part)
        if cut:
            lo, hi = (int(x) if x else None for x in cut.groups())
            return [_walk(item, rest) for item in node[lo:hi]]
        try:
            return _walk(node[int(part)], rest)
        except (ValueError, IndexError):
            raise RenderError(f"no item {part!r} in a list of {len(node)}") from None
    if isinstance(node, dict) and part in node:
        return _walk(node[part], rest)
    keys = ", ".join(list(node)[:12]) if isinstance(node, dict) else type(node).__name__
    raise RenderError(f"no key {part!r} (there: {keys})")


def _flat(value: Any) -> list[Any]:
    if isinstance(value, list):
        return [x for item in value for x in _flat(item)]
    return [value]


def _numbers(values: list[Any], name: str) -> list[Any]:
    if not values and name != "len":
        raise RenderError(f"reducer {name!r} on an empty list")
    for x in values:
        if not isinstance(x, (int, float)):
            raise RenderError(f"reducer {name!r} on a list holding {type(x).__name__} {x!r}")
    return values


REDUCERS = {"mean": statistics.fmean, "std": statistics.pstdev, "min": min, "max": max,
            "sum": sum, "len": len, "first": lambda xs: xs[0], "last": lambda xs: xs[-1]}
"""Reducers over a flattened list of numbers (``std`` the population's, as numpy's default)."""


def reduce_value(value: Any, name: str) -> Any:
    """``value`` (a list, nested or not) reduced by ``name``: a key of ``REDUCERS``, or one with
    ``_each`` appended, which reduces each item of the outer list and gives the list of results."""
    each = name.endswith("_each")
    base = name.removesuffix("_each")
    if base not in REDUCERS:
        raise RenderError(f"unknown reducer {name!r} (reducers: {', '.join(REDUCERS)}, "
                          "each also as NAME_each)")
    if not isinstance(value, list):
        raise RenderError(f"reducer {name!r} on a {type(value).__name__}, not a list")
    if each:
        return [REDUCERS[base](_numbers(_flat(item), name)) for item in value]
    return REDUCERS[base](_numbers(_flat(value), name))


FORMATS = ("ratio", "min")
"""The named formats; ``min`` is also a reducer, which it is while the value is a list."""


def _is_reducer(name: str) -> bool:
    return name.removesuffix("_each") in REDUCERS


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


def _took(wall: Any) -> str:
    if not isinstance(wall, (int, float)):
        return ""
    return f", {wall / 60:.0f} min" if wall >= 60 else f", {wall:.0f} s"


def meta_line(data: dict[str, Any]) -> str:
    """The command, date, commit and wall clock of a results file; for a new summary of runs an
    earlier invocation made (``summary_of_runs_made_by``), that invocation's, its wall clock
    (the file's ``wall_clock_s``), and when the summary was redone; for a summary whose runs
    other invocations trained (``runs_trained_elsewhere``), no wall clock."""
    meta = data.get("meta", {})
    commit = (meta.get("git_commit") or "")[:7] or "—"
    made = data.get("summary_of_runs_made_by")
    if made:
        made_commit = (made.get("git_commit") or "")[:7] or "—"
        return (f"_`{made.get('command', '?')}` — {str(made.get('date', '?'))[:10]}, commit "
                f"{made_commit}{_took(data.get('wall_clock_s'))}; summarised anew "
                f"{str(meta.get('date', '?'))[:10]}, commit {commit}_")
    if data.get("runs_trained_elsewhere"):  # a summary only: its own seconds time nothing
        return (f"_`{meta.get('command', '?')}` — {str(meta.get('date', '?'))[:10]}, commit "
                f"{commit}; a summary of runs trained by other invocations_")
    return (f"_`{meta.get('command', '?')}` — {str(meta.get('date', '?'))[:10]}, commit "
            f"{commit}{_took(meta.get('wall_clock_s'))}_")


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
    path, *steps = (part.strip() for part in rest.split("|"))
    value = lookup(_load(head, cache), path)
    spec = None
    for i, step in enumerate(steps):
        last = i == len(steps) - 1
        if _is_reducer(step) and (isinstance(value, list) or step not in FORMATS):
            value = reduce_value(value, step)  # a reducer on a number stops here
        elif not last or isinstance(value, list):
            raise RenderError(f"unknown reducer {step!r} (reducers: {', '.join(REDUCERS)}, "
                              "each also as NAME_each; the format comes last)")
        else:
            spec = step or None
    if isinstance(value, list):
        raise RenderError(f"a list of {len(value)} needs a reducer ({', '.join(REDUCERS)})")
    return format_value(value, spec)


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
