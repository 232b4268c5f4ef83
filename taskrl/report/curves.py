"""Learning curves: mean ± std over seeds, one line per relabeler (thesis 001, Fig 3.4).

A curve's *label* is its relabeler (its preset for runs without one), plus ``key=value`` for
every config key that differs between the runs of that relabeler in the same env family (a
``--grid`` axis or an ablation, e.g. ``advantage n_candidates=10``), so variants are never
averaged together; the seed never counts, nor a per-seed path such as
``skills_from=.../seed<k>``.
"""

from __future__ import annotations

import json
import os
import re
from collections.abc import Callable, Hashable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from taskrl.errors import TaskRLError


@dataclass(frozen=True)
class RunCurve:
    run_dir: Path
    env: str
    label: str
    seed: int
    steps: np.ndarray
    returns: np.ndarray
    config: dict[str, Any] = field(default_factory=dict, compare=False, repr=False)
    """The run's resolved config (config.yaml)."""
    evals: tuple[dict[str, Any], ...] = field(default=(), compare=False, repr=False)
    """The metrics.jsonl rows that hold an evaluation (``eval_return`` and e.g. V-MPO's
    ``eval/train/success``), in order."""


IGNORED_KEYS = frozenset({"seed", "preset", "run_dir"})
"""Config keys that never name a variant: every seed differs in them, and the preset is the
base of the label where it is one."""

PER_SEED_PATH_KEYS = frozenset({"skills_from"})
"""Config keys holding a path that may name one run per seed (``.../seed<k>``, as
``benchmarks/hippo_compare.py`` fine-tunes each seed's own pretrained skills): a last path
component ``seed<k>`` does not make a variant."""


def _fmt_value(v: Any) -> str:
    if isinstance(v, list | tuple):
        return ",".join(map(str, v))
    return str(v)


def _variant_value(key: str, value: Any) -> Any:
    """``value`` as it names a variant (:data:`PER_SEED_PATH_KEYS`: ``.../seed<k>`` →
    ``.../seed*``)."""
    if key in PER_SEED_PATH_KEYS and isinstance(value, str):
        return re.sub(r"(^|/)seed\d+/?$", r"\1seed*", value)
    return value


def _variant_key(key: str, value: Any) -> str:
    return json.dumps(_variant_value(key, value), sort_keys=True, default=str)


def variant_labels(curves: Sequence[RunCurve], base: Callable[[RunCurve], str],
                   group: Callable[[RunCurve], Hashable]) -> dict[Path, str]:
    """Run dir → ``base(c)`` plus ``key=value`` for each config key (not in
    :data:`IGNORED_KEYS`) whose value differs between the runs of one ``group``, in key
    order."""
    groups: dict[Hashable, list[RunCurve]] = {}
    for c in curves:
        groups.setdefault(group(c), []).append(c)
    out: dict[Path, str] = {}
    for members in groups.values():
        keys = sorted({k for c in members for k in c.config} - IGNORED_KEYS)
        varying = [k for k in keys
                   if len({_variant_key(k, c.config.get(k)) for c in members}) > 1]
        for c in members:
            extra = " ".join(f"{k}={_fmt_value(_variant_value(k, c.config.get(k)))}"
                             for k in varying)
            out[c.run_dir] = f"{base(c)} {extra}".strip()
    return out


def _dirs_holding(top: Path, name: str) -> list[Path]:
    """Directories under ``top`` holding a file ``name``, following symbolic links to
    directories (``Path.rglob`` does not before Python 3.13); each real directory is visited
    once, so a link cycle ends."""
    seen: set[str] = set()
    hits: list[Path] = []
    for root, dirs, files in os.walk(top, followlinks=True):
        real = os.path.realpath(root)
        if real in seen:
            dirs[:] = []
            continue
        seen.add(real)
        if name in files:
            hits.append(Path(root))
    return hits


def find_run_dirs(paths: list[Path]) -> list[Path]:
    """Every run directory (holding ``config.yaml`` and ``metrics.jsonl``) under ``paths``,
    through symbolic links too (a sweep root that links in runs made elsewhere)."""
    found: list[Path] = []
    for p in map(Path, paths):
        if not p.exists():
            raise TaskRLError(f"{p} does not exist; pass run directories or folders holding them")
        if (p / "config.yaml").exists():
            found.append(p)
        else:
            found.extend(sorted(_dirs_holding(p, "config.yaml")))
    runs = [d for d in dict.fromkeys(found) if (d / "metrics.jsonl").exists()]
    if not runs:
        raise TaskRLError(f"no run directories with metrics.jsonl under {', '.join(map(str, paths))}")
    return runs


def load_curves(run_dirs: list[Path]) -> list[RunCurve]:
    from taskrl.rundir import load_config, read_metrics  # one-line errors on damaged files

    curves = []
    for d in run_dirs:
        cfg = load_config(d).to_dict()
        rows = read_metrics(d)  # a torn last line (kill mid-write) left out
        rows = [r for r in rows if "eval_return" in r]
        if not rows:
            continue
        curves.append(RunCurve(
            run_dir=d, env=cfg.get("env", "?"), label=cfg.get("relabeler") or cfg.get("preset", "?"),
            seed=int(cfg.get("seed", 0)),
            steps=np.array([r["env_steps"] for r in rows], float),
            returns=np.array([r["eval_return"] for r in rows], float),
            config=cfg, evals=tuple(rows),
        ))
    names = variant_labels(curves, lambda c: c.label, lambda c: (c.env.split(":")[0], c.label))
    return [replace(c, label=names[c.run_dir]) for c in curves]


def common_grid(steps: list[np.ndarray], values: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Curves on the union of their steps, linearly interpolated, up to the end of the shortest
    (no extrapolation). Returns ``(grid, ys)`` with ys (n_curves, len(grid))."""
    end = min(s[-1] for s in steps)
    grid = np.unique(np.concatenate(steps))
    grid = grid[grid <= end]
    return grid, np.stack([np.interp(grid, s, v) for s, v in zip(steps, values, strict=True)])


def one_per_seed(curves: Sequence[RunCurve]) -> tuple[list[RunCurve], dict[int, int]]:
    """The runs of one curve label with each seed once: repeated runs of a seed (a rerun, a
    copy of a run dir) become one curve, their returns averaged on the common grid of their
    eval steps (the evaluation rows of the first), so a repeat never counts as another seed
    and never narrows a confidence interval. Also returns {seed: number of runs} for every
    repeated seed, for the report to flag."""
    by: dict[int, list[RunCurve]] = {}
    for c in curves:
        by.setdefault(c.seed, []).append(c)
    merged, repeats = [], {}
    for seed, runs in by.items():
        if len(runs) == 1:
            merged.append(runs[0])
            continue
        repeats[seed] = len(runs)
        grid, ys = common_grid([c.steps for c in runs], [c.returns for c in runs])
        merged.append(replace(runs[0], steps=grid, returns=ys.mean(axis=0)))
    return merged, repeats


def repeats_note(repeats: dict[int, int]) -> str:
    """``"seed 0 ×3, seed 2 ×2"``: the flag of :func:`one_per_seed`'s repeated seeds."""
    return ", ".join(f"seed {s} ×{n}" for s, n in sorted(repeats.items()))


def aggregate(curves: list[RunCurve]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean and std over runs on the union of their eval steps (linear interpolation, no
    extrapolation past the shortest run). Returns ``(steps, mean, std)``."""
    grid, ys = common_grid([c.steps for c in curves], [c.returns for c in curves])
    return grid, ys.mean(axis=0), ys.std(axis=0)


def _group(curves: list[RunCurve]) -> dict[str, dict[str, list[RunCurve]]]:
    """Env family (the env name before any ``:options``, so e.g. ML10 with demonstrations and
    ML10 rewards-only share a figure) → preset label → runs."""
    groups: dict[str, dict[str, list[RunCurve]]] = {}
    for c in curves:
        groups.setdefault(c.env.split(":")[0], {}).setdefault(c.label, []).append(c)
    return groups


def _file_name(text: str) -> str:
    """``text`` with every character outside ``[A-Za-z0-9._-]`` replaced by ``_``."""
    return re.sub(r"[^A-Za-z0-9._-]", "_", text)


def write_report(paths: list[Path], out_dir: Path,
                 force: bool = False) -> tuple[list[Path], Path]:
    """One PNG per env (a line per relabeler, mean ± std band) and ``report.md``; files already
    in ``out_dir`` are replaced only with ``force``."""
    import matplotlib

    from taskrl.outputs import refuse_overwrite

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    curves = load_curves(find_run_dirs(paths))
    if not curves:
        raise TaskRLError("the runs hold no evaluations yet; train longer than eval_every")
    groups = _group(curves)
    refuse_overwrite([out_dir / "report.md", *(out_dir / f"{_file_name(env)}.png"
                                               for env in groups)], force, "taskrl report")
    out_dir.mkdir(parents=True, exist_ok=True)
    pngs: list[Path] = []
    lines = [("| env | curve (relabeler or preset, + differing settings) | seeds | env steps | "
              "final eval return (mean ± std) |"),
             "|---|---|---|---|---|"]
    flagged: list[str] = []
    for env, by_label in sorted(groups.items()):
        fig, ax = plt.subplots(figsize=(6, 4))
        for label, runs in sorted(by_label.items()):
            group, repeats = one_per_seed(runs)
            steps, mean, std = aggregate(group)
            ax.plot(steps, mean, label=f"{label} (n={len(group)})")
            ax.fill_between(steps, mean - std, mean + std, alpha=0.2)
            finals = np.array([c.returns[-1] for c in group])
            seeds = f"{len(group)}" + (f" ({repeats_note(repeats)}: repeats averaged)"
                                       if repeats else "")
            if repeats:
                flagged.append(f"{env} {label}: {repeats_note(repeats)}")
            lines.append(f"| {env} | {label} | {seeds} | {int(min(c.steps[-1] for c in group))}"
                         f" | {finals.mean():.3f} ± {finals.std():.3f} |")
        ax.set_xlabel("environment steps")
        ax.set_ylabel("eval return")
        ax.set_title(env)
        ax.legend()
        fig.tight_layout()
        png = out_dir / f"{_file_name(env)}.png"
        fig.savefig(png, dpi=110)
        plt.close(fig)
        pngs.append(png)
    if flagged:
        lines += ["", "Repeated seeds (runs of one seed averaged into one, so n counts distinct "
                  "seeds): " + "; ".join(flagged) + "."]
    md = out_dir / "report.md"
    md.write_text("\n".join(lines) + "\n")
    return pngs, md


def plot_single_run(run_dir: Path) -> Path | None:
    """``curve.png`` of one run's eval return; ``None`` when it has no evaluation yet."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    curves = load_curves([Path(run_dir)])
    if not curves:
        return None
    c = curves[0]
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.plot(c.steps, c.returns, marker="o", ms=3)
    ax.set_xlabel("environment steps")
    ax.set_ylabel("eval return")
    ax.set_title(f"{c.env} / {c.label} / seed {c.seed}")
    fig.tight_layout()
    path = Path(run_dir) / "curve.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
