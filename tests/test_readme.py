"""docs/usage.md's preset table names exactly the registered presets (DEVELOPERS.md: "Keep
README.md true: ... the list of presets"), with the pattern rules the README states above it."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from taskrl.presets import PRESETS, hippo_fig2_3

README = Path(__file__).resolve().parents[1] / "docs" / "usage.md"
HIERARCHICAL_ENVS = "{" + ",".join(hippo_fig2_3.ENVS) + "}"
"""What ``{env}`` stands for in the table: the hierarchical envs' preset keys."""
ROW_SUFFIX = "[-quick]"
"""A pattern of its own that applies to every other pattern of its row."""


def expand(pattern: str) -> list[str]:
    """Every name a pattern stands for: ``{a,b}`` alternatives, ``[x]`` optional parts."""
    m = re.search(r"\{([^{}]*)\}|\[([^\[\]]*)\]", pattern)
    if m is None:
        return [pattern]
    options = m.group(1).split(",") if m.group(1) is not None else ["", m.group(2)]
    return [name for option in options
            for name in expand(pattern[: m.start()] + option + pattern[m.end():])]


def table_patterns(text: str) -> list[str]:
    """The patterns in the first column of the table under ``## Presets``."""
    section = text.split("\n## Presets\n", 1)[1].split("\n## ", 1)[0]
    patterns = []
    for line in section.splitlines():
        if not line.startswith("| `"):
            continue
        row = re.findall(r"`([^`]+)`", line.split("|")[1])
        suffix = ROW_SUFFIX if ROW_SUFFIX in row else ""
        patterns += [p.replace("{env}", HIERARCHICAL_ENVS) + suffix for p in row
                     if p != ROW_SUFFIX]
    return patterns


def readme_presets(text: str) -> set[str]:
    return {name for p in table_patterns(text) for name in expand(p)}


def test_expand_follows_the_stated_rules() -> None:
    assert expand("a-{x,y}[-quick]") == ["a-x", "a-x-quick", "a-y", "a-y-quick"]
    text = "\n## Presets\n\n| preset | what |\n|---|---|\n| `p-{env}`, `q` `[-quick]` | d |\n"
    assert readme_presets(text) == {f"{a}{s}" for a in (
        "p-snakegather", "p-antgather", "p-hopperblock", "p-halfcheetahblock", "q")
        for s in ("", "-quick")}


@pytest.mark.parametrize("where", ["README", "registry"])
def test_readme_table_and_registry_name_the_same_presets(where: str) -> None:
    listed = readme_presets(README.read_text())
    if where == "README":
        assert sorted(listed - set(PRESETS)) == [], "README lists presets that do not exist"
    else:
        assert sorted(set(PRESETS) - listed) == [], "presets missing from README's table"
