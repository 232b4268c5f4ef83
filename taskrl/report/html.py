"""``taskrl report DIR... --html``: one self-contained HTML page per sweep.

A page holds, per env family (the env name before any ``:options``):

- learning curves (eval return over env steps; for Meta-World also train / test trial
  success), one line per label with the mean over seeds and its 95 % percentile-bootstrap
  band (:func:`taskrl.report.stats.mean_band`; curves on the union of the seeds' eval steps,
  up to the shortest run, as :func:`taskrl.report.curves.aggregate`);
- a final-performance table: the last evaluation of each seed, mean with a bootstrap
  interval and, with at least :data:`~taskrl.report.stats.MIN_IQM_SEEDS` seeds, the
  interquartile mean with its stratified-bootstrap interval (Agarwal et al. 2021; an
  interval plot beside it);
- the thesis's own layout where the runs reproduce one: thesis 001 Fig 3.4's strategies for
  Generalized Hindsight runs, Tables 2.1 (zero-shot transfer) and 2.2 (skill diversity) for
  HiPPO / PPO Gather runs, per-trial success for Meta-World ML10 / ML45 (thesis 003
  Figs 5.3-5.6), with the thesis's reported numbers beside ours, read from
  ``thesis_numbers.yaml`` (every number cites its figure / table and page).

Table 2.1 and 2.2 need rollouts, which a report does not do: their "ours" columns come from the
``transfer.json`` / ``skill_diversity.json`` that ``taskrl transfer`` / ``taskrl skills``
wrote, found in each run's ``eval/``, in ``taskrl-results/<run name>/`` or in the files /
folders passed as ``extra`` (``--with``); entries are matched to runs by their ``run_dir``.

A *label* is the run's preset, plus the config keys that differ between runs of that preset in
the sweep (a ``--grid`` axis), e.g. ``gh-pointreacher-air lr=0.001``. Plots are inline SVG
(matplotlib), styles inline: the page opens without a network. Nothing is written into the
run directories.
"""

from __future__ import annotations

import html
import io
import json
import re
import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from taskrl.errors import TaskRLError
from taskrl.report.curves import (
    RunCurve,
    common_grid,
    find_run_dirs,
    load_curves,
    one_per_seed,
    repeats_note,
    variant_labels,
)
from taskrl.report.stats import (
    BAND_RESAMPLES,
    CONFIDENCE,
    IQM_RESAMPLES,
    MIN_IQM_SEEDS,
    iqm_ci,
    mean_band,
    mean_ci,
)

THESIS_NUMBERS = Path(__file__).with_name("thesis_numbers.yaml")
MANIFEST_NAMES = ("sweep.json", "manifest.json", "sweep_manifest.json")
"""Sweep manifests the page summarises when a sweep dir holds one (first found wins; any
other ``*manifest*.json`` at the sweep root is read too)."""
GATHER = ("SnakeGather", "AntGather")
METAWORLD = ("ML10", "ML45")
PERTURBATIONS = ("mass", "damping", "inertia", "friction")


@cache
def thesis_numbers() -> dict[str, Any]:
    """The parsed ``thesis_numbers.yaml``."""
    return yaml.safe_load(THESIS_NUMBERS.read_text())


def base_preset(preset: str) -> str:
    """The thesis preset a ``-quick`` variant scales down."""
    return preset.removesuffix("-quick")


# ---- loading a sweep ---------------------------------------------------------------------
@dataclass
class Sweep:
    """The runs under one report argument."""

    root: Path
    curves: list[RunCurve]
    no_evals: list[Path] = field(default_factory=list)
    manifest: dict[str, Any] | None = None
    manifest_path: Path | None = None
    extras: dict[str, dict[Path, Any]] = field(default_factory=dict)
    """``{"transfer": {run dir: rows}, "skills": {run dir: row}}`` found for these runs."""

    @property
    def name(self) -> str:
        return self.root.resolve().name or str(self.root)


def _read_manifest(root: Path) -> tuple[dict[str, Any] | None, Path | None]:
    if not root.is_dir():
        return None, None
    names = [root / n for n in MANIFEST_NAMES]
    names += sorted(p for p in root.glob("*manifest*.json") if p not in names)
    for path in names:
        if path.is_file():
            try:
                data = json.loads(path.read_text())
            except (OSError, ValueError):
                return {"note": f"{path.name} could not be read (damaged json)"}, path
            return (data if isinstance(data, dict) else {"entries": data}), path
    return None, None


def _extra_files(run_dirs: Sequence[Path], extra: Iterable[Path]) -> list[Path]:
    from taskrl.outputs import RESULTS_DIR, default_out

    names = ("transfer.json", "skill_diversity.json")
    places: list[Path] = []
    for d in run_dirs:
        places += [d / "eval" / n for n in names]
        places += [default_out([d]) / n for n in names]
        places += [RESULTS_DIR / d.resolve().name / n for n in names]  # before the hash names
    for p in map(Path, extra):
        if p.is_dir():
            places += sorted(q for n in names for q in p.rglob(n))
        elif p.is_file():
            places.append(p)
        else:
            raise TaskRLError(f"--with {p}: no such file or folder; pass transfer.json / "
                              "skill_diversity.json files or folders holding them")
    return [p for p in dict.fromkeys(places) if p.is_file()]


def _load_extras(run_dirs: Sequence[Path], extra: Iterable[Path]) -> dict[str, dict[Path, Any]]:
    """Table 2.1 / 2.2 results (``taskrl transfer`` / ``taskrl skills`` output) of these runs,
    by resolved run dir."""
    ours = {d.resolve() for d in run_dirs}
    out: dict[str, dict[Path, Any]] = {"transfer": {}, "skills": {}}
    for path in _extra_files(run_dirs, extra):
        try:
            data = json.loads(path.read_text())
        except (OSError, ValueError):
            continue
        if isinstance(data, dict) and isinstance(data.get("runs"), list):  # transfer.json
            for run in data["runs"]:
                if isinstance(run, dict) and "run_dir" in run and "rows" in run:
                    d = Path(run["run_dir"]).resolve()
                    if d in ours:
                        out["transfer"][d] = run["rows"]
        elif isinstance(data, list):  # skill_diversity.json
            for row in data:
                if isinstance(row, dict) and "run_dir" in row:
                    d = Path(row["run_dir"]).resolve()
                    if d in ours:
                        out["skills"][d] = row
    return out


def load_sweep(path: Path, extra: Iterable[Path] = ()) -> Sweep:
    """The runs under ``path`` (a sweep dir, a run dir or any folder of runs), its manifest if
    any, and the transfer / skill-diversity results found for them."""
    path = Path(path)
    run_dirs = find_run_dirs([path])
    curves = load_curves(run_dirs)
    with_evals = {c.run_dir for c in curves}
    manifest, mpath = _read_manifest(path)
    return Sweep(root=path, curves=curves, no_evals=[d for d in run_dirs if d not in with_evals],
                 manifest=manifest, manifest_path=mpath, extras=_load_extras(run_dirs, extra))


# ---- labels and groups -------------------------------------------------------------------
def labels(curves: Sequence[RunCurve]) -> dict[Path, str]:
    """Run dir → label: the preset plus the keys that vary between its runs (not the seed)."""
    def preset(c: RunCurve) -> str:
        return str(c.config.get("preset", c.label))

    return variant_labels(curves, preset, preset)


def family_of(c: RunCurve) -> str:
    return c.env.split(":")[0]


@dataclass
class Group:
    """The seeds of one label in one family."""

    label: str
    curves: list[RunCurve]
    """One per distinct seed (:func:`~taskrl.report.curves.one_per_seed`)."""
    repeats: dict[int, int] = field(default_factory=dict)
    """Seeds that had several runs (averaged into one curve): {seed: runs}."""

    @property
    def seeds_cell(self) -> str:
        """The number of distinct seeds, with the repeated ones flagged."""
        flag = f" ({repeats_note(self.repeats)}: repeats averaged)" if self.repeats else ""
        return f"{len(self.curves)}{flag}"

    @property
    def config(self) -> dict[str, Any]:
        return self.curves[0].config

    @property
    def preset(self) -> str:
        return str(self.config.get("preset", self.label))

    @property
    def finals(self) -> np.ndarray:
        return np.array([c.returns[-1] for c in self.curves], float)

    def final_metric(self, key: str) -> np.ndarray | None:
        """``key`` at each seed's last evaluation that has it (None if no seed has it)."""
        vals = [next((r[key] for r in reversed(c.evals) if key in r), None) for c in self.curves]
        vals = [float(v) for v in vals if isinstance(v, int | float)]
        return np.array(vals, float) if vals else None

    def metric_curves(self, key: str) -> tuple[list[np.ndarray], list[np.ndarray]]:
        steps, values = [], []
        for c in self.curves:
            rows = [r for r in c.evals if isinstance(r.get(key), int | float)]
            if rows:
                steps.append(np.array([r["env_steps"] for r in rows], float))
                values.append(np.array([r[key] for r in rows], float))
        return steps, values


def group_families(curves: Sequence[RunCurve]) -> dict[str, list[Group]]:
    names = labels(curves)
    fams: dict[str, dict[str, list[RunCurve]]] = {}
    for c in sorted(curves, key=lambda c: (names[c.run_dir], c.seed, str(c.run_dir))):
        fams.setdefault(family_of(c), {}).setdefault(names[c.run_dir], []).append(c)
    return {f: [Group(lab, *one_per_seed(cs)) for lab, cs in sorted(g.items())]
            for f, g in sorted(fams.items())}


# ---- formatting --------------------------------------------------------------------------
def esc(x: Any) -> str:
    return html.escape(str(x), quote=True)


def _num(x: float | None, digits: int = 3) -> str:
    if x is None or not np.isfinite(x):
        return "–"
    return f"{x:.{digits}f}"


def _ci(values: np.ndarray | None, digits: int = 3, pct: bool = False) -> str:
    """``mean [low, high]`` over seeds (a lone value alone)."""
    if values is None or len(values) == 0:
        return "–"
    scale, unit = (100.0, "%") if pct else (1.0, "")
    m, lo, hi = mean_ci(values)
    if len(values) < 2:
        return f"{_num(m * scale, digits)}{unit}"
    return (f"{_num(m * scale, digits)}{unit} <span class=ci>[{_num(lo * scale, digits)}, "
            f"{_num(hi * scale, digits)}]</span>")


def _iqm_cell(scores: np.ndarray | None, digits: int = 3, pct: bool = False) -> str:
    if scores is None or scores.shape[0] < MIN_IQM_SEEDS:
        n = 0 if scores is None else scores.shape[0]
        return f"<span class=na title='IQM needs at least {MIN_IQM_SEEDS} seeds'>n={n} &lt; " \
               f"{MIN_IQM_SEEDS}</span>"
    scale, unit = (100.0, "%") if pct else (1.0, "")
    m, lo, hi = iqm_ci(scores)
    return (f"{_num(m * scale, digits)}{unit} <span class=ci>[{_num(lo * scale, digits)}, "
            f"{_num(hi * scale, digits)}]</span>")


_TAG = re.compile(r"<[^>]+>")
_NUMERIC = re.compile(r"^\s*([-+≈≤–−]|\d|n=)")


def _table(headers: Sequence[str], rows: Sequence[Sequence[str]], cls: str, family: str,
           caption: str = "") -> str:
    head = "".join(f"<th>{h}</th>" for h in headers)
    body = "".join("<tr>" + "".join(
        f"<td class=n>{c}</td>" if _NUMERIC.match(_TAG.sub("", c)) else f"<td>{c}</td>"
        for c in r) + "</tr>" for r in rows)
    cap = f"<caption>{caption}</caption>" if caption else ""
    return (f"<table class='{cls}' data-family='{esc(family)}'>{cap}<thead><tr>{head}</tr>"
            f"</thead><tbody>{body}</tbody></table>")


# ---- plots (inline SVG) ------------------------------------------------------------------
_ID = re.compile(r'id="([^"]+)"')


def _svg(fig: Any, prefix: str) -> str:
    """``fig`` as an inline ``<svg>`` element whose ids carry ``prefix`` (several SVGs share
    one page, and matplotlib's ids are only unique within one file)."""
    import matplotlib.pyplot as plt

    buf = io.StringIO()
    fig.savefig(buf, format="svg", metadata={"Date": None})
    plt.close(fig)
    text = buf.getvalue()
    text = text[text.index("<svg"):]
    for old in set(_ID.findall(text)):
        new = f"{prefix}-{old}"
        text = (text.replace(f'id="{old}"', f'id="{new}"').replace(f"#{old})", f"#{new})")
                .replace(f'"#{old}"', f'"#{new}"'))
    return text


_COLORS = ["#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2",
           "#7f7f7f", "#bcbd22", "#17becf"]


def _curve_plot(groups: Sequence[Group], key: str | None, title: str, ylabel: str,
                prefix: str, thesis_lines: dict[str, float] | None = None) -> str | None:
    """Mean and 95 % bootstrap band per group of ``key`` (None: eval_return)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7.2, 4.2))
    drawn = 0
    for i, g in enumerate(groups):
        if key is None:
            steps, values = [c.steps for c in g.curves], [c.returns for c in g.curves]
        else:
            steps, values = g.metric_curves(key)
        if not steps:
            continue
        color = _COLORS[i % len(_COLORS)]
        grid, ys = common_grid(steps, values)
        mean, lo, hi = mean_band(ys, seed=i)
        ax.plot(grid, mean, color=color, label=f"{g.label} (n={len(steps)})")
        if len(steps) > 1:
            ax.fill_between(grid, lo, hi, color=color, alpha=0.2, linewidth=0)
        if thesis_lines and g.label in thesis_lines:
            ax.axhline(thesis_lines[g.label], color=color, linestyle=":", linewidth=1.2,
                       label=f"thesis: {thesis_lines[g.label]:g}")
        drawn += 1
    if not drawn:
        plt.close(fig)
        return None
    ax.set_xlabel("environment steps")
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="best")
    fig.tight_layout()
    return _svg(fig, prefix)


def _iqm_plot(rows: Sequence[tuple[str, float, float, float]], title: str, prefix: str) -> str:
    """rliable-style interval plot: the IQM of each label with its 95 % CI."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7.2, 0.6 + 0.45 * len(rows)))
    for i, (label, m, lo, hi) in enumerate(rows):
        color = _COLORS[i % len(_COLORS)]
        ax.barh(i, hi - lo, left=lo, height=0.6, color=color, alpha=0.35)
        ax.plot([m, m], [i - 0.3, i + 0.3], color=color, linewidth=2)
    ax.set_yticks(range(len(rows)), [r[0] for r in rows], fontsize=8)
    ax.invert_yaxis()
    ax.set_xlabel("IQM of the final eval return (95 % stratified bootstrap CI)")
    ax.set_title(title, fontsize=10)
    ax.grid(axis="x", alpha=0.3)
    fig.tight_layout()
    return _svg(fig, prefix)


def _figure(svg: str, caption: str, kind: str, family: str) -> str:
    return (f"<figure class='plot' data-kind='{kind}' data-family='{esc(family)}'>{svg}"
            f"<figcaption>{caption}</figcaption></figure>")


# ---- thesis numbers ----------------------------------------------------------------------
def _rows_for(section: str, preset: str) -> list[dict[str, Any]]:
    rows = thesis_numbers()[section].get("rows", [])
    return [r for r in rows if base_preset(preset) in r.get("presets", [])]


def _cite(section: str) -> str:
    return thesis_numbers()[section]["cite"]


def _claims_box(section: str, extra: str = "") -> str:
    t = thesis_numbers()[section]
    seeds = f" The thesis used {t['seeds']} seed(s) per curve." if "seeds" in t else ""
    claims = "".join(f"<li>“{esc(c)}”</li>" for c in t.get("claims", []))
    return (f"<div class='thesis'><b>Thesis: {esc(t['cite'])}.</b> The text reports curves, "
            f"no numbers, for this figure.{seeds}<ul>{claims}</ul>{extra}</div>")


def _quick_note(groups: Sequence[Group]) -> str:
    quick = sorted({g.preset for g in groups if g.preset.endswith("-quick")})
    if not quick:
        return ""
    return (f"<p class=note>{esc(', '.join(quick))}: scaled-down (<code>-quick</code>) presets; "
            "the thesis's budget and network sizes differ, so its numbers are a reference, "
            "not a target for these runs.</p>")


# ---- family sections ---------------------------------------------------------------------
def _final_table(family: str, groups: Sequence[Group]) -> tuple[str, str]:
    """The final-performance table and (with ≥ MIN_IQM_SEEDS seeds somewhere) the IQM plot."""
    rows, iqm_rows = [], []
    for g in groups:
        last = [int(c.steps[-1]) for c in g.curves]
        steps = f"{min(last)}" if min(last) == max(last) else f"{min(last)}–{max(last)}"
        finals = g.finals
        rows.append([esc(g.label), g.seeds_cell, steps, _ci(finals),
                     _num(float(finals.std())), _iqm_cell(finals[:, None])])
        if len(finals) >= MIN_IQM_SEEDS:
            iqm_rows.append((g.label, *iqm_ci(finals[:, None])))
    table = _table(
        ["label", "seeds", "env steps", f"final eval return: mean [{CONFIDENCE:.0%} CI]",
         "std", f"IQM [{CONFIDENCE:.0%} CI]"], rows, "final", family,
        "Final performance: each seed's last evaluation")
    plot = ""
    if iqm_rows:
        plot = _figure(_iqm_plot(iqm_rows, f"{family}: interquartile mean over seeds",
                                 f"iqm-{_slug(family)}"),
                       f"{esc(family)}: IQM of the final eval return with its 95 % stratified "
                       "bootstrap interval (labels with ≥ 5 seeds).", "iqm", family)
    return table, plot


def _gh_table(family: str, groups: Sequence[Group]) -> str:
    """Thesis 001 Fig 3.4's strategies, in the thesis's order."""
    t = thesis_numbers()["thesis_001_fig_3_4"]
    order = list(t["strategies"])
    gh = [g for g in groups if g.config.get("algo") == "hindsight"]
    if not gh:
        return ""
    gh.sort(key=lambda g: (order.index(g.config.get("relabeler"))
                           if g.config.get("relabeler") in order else len(order), g.label))
    means = {g.label: float(g.finals.mean()) for g in gh}
    ranked = sorted(means, key=lambda k: -means[k])
    rows = []
    for g in gh:
        rel = str(g.config.get("relabeler"))
        rows.append([esc(t["strategies"].get(rel, rel)), f"<code>{esc(rel)}</code>",
                     esc(g.label), g.seeds_cell, _ci(g.finals), _iqm_cell(g.finals[:, None]),
                     str(ranked.index(g.label) + 1)])
    panel = t["panels"].get(family)
    cap = (f"Thesis 001 Fig 3.4{panel or ''} layout: strategies in the thesis's order"
           + ("" if panel else f" ({esc(family)} is not one of the panels this file names)"))
    table = _table(["strategy (thesis)", "relabeler", "label", "seeds",
                    "final eval return [95% CI]", "IQM [95% CI]", "rank (by mean)"],
                   rows, "thesis-fig34", family, cap)
    checks = _gh_checks(gh)
    return table + _claims_box("thesis_001_fig_3_4", checks)


def _gh_checks(gh: Sequence[Group]) -> str:
    """The thesis's orderings, checked on our final means (means only: say so)."""
    by_rel: dict[str, float] = {}
    for g in gh:
        rel = str(g.config.get("relabeler"))
        by_rel[rel] = max(by_rel.get(rel, -np.inf), float(g.finals.mean()))
    items = []
    for ours in ("air", "advantage"):
        for base in ("none", "random", "her"):
            if ours in by_rel and base in by_rel:
                ok = by_rel[ours] > by_rel[base]
                items.append(f"<li>{ours} &gt; {base}: <b class={'yes' if ok else 'no'}>"
                             f"{'yes' if ok else 'no'}</b> ({by_rel[ours]:.3f} vs "
                             f"{by_rel[base]:.3f})</li>")
    if not items:
        return ""
    return ("<p>In this sweep, by mean final eval return (overlapping intervals make an "
            f"ordering uncertain):</p><ul class=checks>{''.join(items)}</ul>")


def _transfer_of(g: Group, sweep: Sweep) -> dict[str, list[float]] | None:
    """Per perturbation kind (and ``initial``): each seed's mean return, from transfer.json."""
    found = [sweep.extras["transfer"].get(c.run_dir.resolve()) for c in g.curves]
    found = [f for f in found if f]
    if not found:
        return None
    out: dict[str, list[float]] = {}
    for rows in found:
        for r in rows:
            kind = r.get("kind") or "initial"
            out.setdefault(kind, []).append(float(r["return_mean"]))
    return out


def _pct(value: float, initial: float) -> str:
    return "" if initial == 0 else f" ({100 * (value - initial) / abs(initial):+.0f}%)"


def _table_2_1(family: str, groups: Sequence[Group], sweep: Sweep) -> str:
    sec = "thesis_001_table_2_1"
    order = [r["algorithm"] for r in thesis_numbers()[sec]["rows"]]

    def key(g: Group) -> tuple[int, str]:
        th = [r["algorithm"] for r in _rows_for(sec, g.preset)]
        return (order.index(th[0]) if th else len(order), g.label)

    rows, missing = [], []
    for g in sorted(groups, key=key):
        thesis = [r for r in _rows_for(sec, g.preset) if r["env"] == family]
        ours = _transfer_of(g, sweep)
        if not thesis and ours is None:
            continue
        th = thesis[0] if thesis else None
        if ours is None:
            missing.append(g.label)
        ours_init = (float(np.mean(ours["initial"])) if ours and "initial" in ours
                     else float(g.finals.mean()))
        src = "" if ours and "initial" in ours else "<sup>†</sup>"
        cells = [esc(th["algorithm"]) if th else "–", esc(g.label), g.seeds_cell,
                 f"{_num(ours_init, 2)}{src}", _num(th["initial"], 2) if th else "–"]
        for kind in PERTURBATIONS:
            if ours and kind in ours:
                v = float(np.mean(ours[kind]))
                cells.append(f"{_num(v, 2)}{_pct(v, ours_init)}")
            else:
                cells.append("–")
            cells.append(f"{_num(th[kind], 2)} ({th['change_pct'][kind]:+d}%)" if th else "–")
        rows.append(cells)
    if not rows:
        return ""
    headers = ["algorithm (thesis)", "label", "seeds", "initial: ours", "initial: thesis"]
    for kind in PERTURBATIONS:
        headers += [f"{kind}: ours", f"{kind}: thesis"]
    note = ("<p class=note>† no <code>transfer.json</code> for these runs: the mean final "
            "eval return stands in for the initial-env return, and the perturbation columns are "
            "empty. Run <code>taskrl transfer RUN_DIR...</code> (25 rollouts per env, Table "
            "2.1's) and pass its output with <code>--with</code>"
            + (f" (missing: {esc(', '.join(missing))})" if missing else "") + ".</p>"
            if missing or any("†" in r[3] for r in rows) else "")
    return _table(headers, rows, "thesis-table21", family,
                  f"{esc(_cite(sec))}: zero-shot transfer (ours: mean over seeds of each seed's "
                  "mean return over the rollouts)") + note


def _skills_kind(g: Group) -> str:
    return "given" if g.config.get("skills_from") else "random"


def _table_2_2(family: str, groups: Sequence[Group], sweep: Sweep) -> str:
    sec = "thesis_001_table_2_2"
    trows = [r for r in thesis_numbers()[sec]["rows"] if r["env"] == family]
    rows = []
    for g in groups:
        if g.config.get("algo") != "hippo":
            continue
        stats = [sweep.extras["skills"].get(c.run_dir.resolve()) for c in g.curves]
        stats = [s for s in stats if s]
        th = next((r for r in trows if r["skills"] == _skills_kind(g)), None)
        cells = [esc(th["algorithm"]) if th else f"HiPPO on {_skills_kind(g)} skills",
                 esc(g.label), f"{len(stats)}/{len(g.curves)}"]
        for ours_key, th_key in (("cos_traj", "cos"), ("eps", "eps"), ("pi_z", "pi_z")):
            if stats:
                m = float(np.mean([s[f"{ours_key}_mean"] for s in stats]))
                sd = float(np.mean([s[f"{ours_key}_std"] for s in stats]))
                cells.append(f"{_num(m, 2)} ± {_num(sd, 2)}")
            else:
                cells.append("–")
            cells.append(f"{th[th_key][0]:.2f} ± {th[th_key][1]:.2f}" if th else "–")
        rows.append(cells)
    if not rows:
        return ""
    headers = ["algorithm (thesis)", "label", "seeds with stats", "cosine sim.: ours",
               "cosine sim.: thesis", "max_{z'≠z} π_l(a|s,z'): ours", "… thesis",
               "π_l(a|s,z_kp): ours", "… thesis"]
    note = ("<p class=note>Ours: the mean over seeds of each seed's batch mean ± batch std, from "
            "<code>skill_diversity.json</code> (<code>taskrl skills RUN_DIR...</code>; pass it "
            "with <code>--with</code>). “–”: no such file found for these runs.</p>")
    return _table(headers, rows, "thesis-table22", family,
                  f"{esc(_cite(sec))}: skill diversity (Lemma 1)") + note


def _mw_keys(groups: Sequence[Group], split: str) -> list[str]:
    keys = {k for g in groups for c in g.curves for r in c.evals for k in r}
    trials = sorted((k for k in keys if k.startswith(f"eval/{split}/success/trial_")),
                    key=lambda k: int(k.rsplit("_", 1)[1]))
    return trials


def _mw_thesis(g: Group, split: str) -> str:
    for sec in ("thesis_003_fig_5_3", "thesis_003_fig_5_5", "thesis_003_fig_5_6"):
        for r in _rows_for(sec, g.preset):
            v = r.get(f"{split}_success")
            if isinstance(v, dict) and "value" in v:
                return (f"{'≈ ' if v.get('approx') else ''}{100 * v['value']:.0f}%"
                        f"<sup title='{esc(_cite(sec))}'>[{sec[-3:].replace('_', '.')}]</sup>")
            if isinstance(v, dict) and "at_most" in v:
                return (f"≤ {100 * v['at_most']:.0f}%"
                        f"<sup title='{esc(_cite(sec))}'>[{sec[-3:].replace('_', '.')}]</sup>")
    return "–"


def _mw_section(family: str, groups: Sequence[Group]) -> str:
    """Per-trial success at the last evaluation (thesis 003 Figs 5.3-5.6), ours and thesis."""
    out = []
    for split in ("train", "test"):
        trials = _mw_keys(groups, split)
        overall = f"eval/{split}/success"
        if not trials and not any(g.final_metric(overall) is not None for g in groups):
            continue
        rows = []
        for g in groups:
            cells = [esc(g.label), g.seeds_cell]
            cells += [_ci(g.final_metric(k), 1, pct=True) for k in trials]
            finals = g.final_metric(overall)
            cells.append(_ci(finals, 1, pct=True))
            cells.append(_iqm_cell(_task_scores(g, split), 1, pct=True))
            cells.append(_mw_thesis(g, split))
            rows.append(cells)
        headers = (["label", "seeds"] + [f"trial {int(k.rsplit('_', 1)[1]) + 1}" for k in trials]
                   + ["all trials [95% CI]", "IQM over seeds × tasks [95% CI]",
                      "thesis (end of training)"])
        out.append(_table(headers, rows, f"mw-{split}", family,
                          f"{family} {split} tasks: average trial success at the last "
                          "evaluation, per trial index (thesis 003 §5.2)"))
    if not out:
        return ""
    quotes = []
    for g in groups:
        for sec in ("thesis_003_fig_5_3", "thesis_003_fig_5_5", "thesis_003_fig_5_6"):
            for r in _rows_for(sec, g.preset):
                quotes.append(f"<li><b>{esc(g.label)}</b> — {esc(_cite(sec))}: "
                              f"“{esc(r['quote'])}”</li>")
    box = ("<div class='thesis'><b>Thesis 003</b> (numbers above read from these sentences; "
           "the figures themselves are curves; its Meta-World budgets are 4e8 (ML10) and 1.5e9 "
           f"(ML45) env steps):<ul>{''.join(dict.fromkeys(quotes))}</ul></div>" if quotes else "")
    return "".join(out) + box


def _task_scores(g: Group, split: str) -> np.ndarray | None:
    """(seeds, tasks) success per task at the last evaluation, for the stratified IQM."""
    prefix = f"eval/{split}/success/"
    per_seed = []
    for c in g.curves:
        last = next((r for r in reversed(c.evals) if any(k.startswith(prefix) for k in r)), None)
        if last is None:
            return None
        per_seed.append({k: float(v) for k, v in last.items()
                         if k.startswith(prefix) and not k[len(prefix):].startswith("trial_")})
    tasks = sorted(set.intersection(*(set(s) for s in per_seed))) if per_seed else []
    if not tasks:
        return None
    return np.array([[s[t] for t in tasks] for s in per_seed], float)


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9_-]", "_", text)


def _thesis_lines(family: str, groups: Sequence[Group], split: str | None) -> dict[str, float]:
    """Dotted reference lines: Table 2.1's initial-env final return on Gather return plots,
    thesis 003's end-of-training success on Meta-World success plots."""
    out: dict[str, float] = {}
    for g in groups:
        if split is None and family in GATHER:
            r = [r for r in _rows_for("thesis_001_table_2_1", g.preset) if r["env"] == family]
            if r:
                out[g.label] = float(r[0]["initial"])
        elif split is not None:
            for sec in ("thesis_003_fig_5_3", "thesis_003_fig_5_6"):
                for r in _rows_for(sec, g.preset):
                    v = r.get(f"{split}_success")
                    if isinstance(v, dict) and "value" in v:
                        out[g.label] = float(v["value"])
    return out


def family_section(family: str, groups: Sequence[Group], sweep: Sweep, index: int) -> str:
    parts = [f"<section class='family' id='fam-{_slug(family)}'><h2>{esc(family)}</h2>"]
    parts.append(_quick_note(groups))
    svg = _curve_plot(groups, None, f"{family}: eval return (mean, 95% bootstrap CI over seeds)",
                      "eval return", f"f{index}-ret", _thesis_lines(family, groups, None))
    if svg:
        parts.append(_figure(svg, f"{esc(family)}: learning curves, the mean over seeds with its "
                             f"95 % percentile-bootstrap band ({BAND_RESAMPLES} resamples); "
                             "dotted: the thesis's final value where it gives one.",
                             "curve", family))
    if family in METAWORLD:
        for split in ("train", "test"):
            svg = _curve_plot(groups, f"eval/{split}/success",
                              f"{family} {split} tasks: average trial success",
                              "trial success", f"f{index}-{split}",
                              _thesis_lines(family, groups, split))
            if svg:
                parts.append(_figure(svg, f"{esc(family)} {split} tasks: average trial success "
                                     "(mean, 95 % bootstrap band over seeds; dotted: thesis "
                                     "003's end-of-training value).", "success", family))
    table, iqm_plot = _final_table(family, groups)
    parts += [table, iqm_plot]
    if any(g.config.get("algo") == "hindsight" for g in groups):
        parts.append(_gh_table(family, groups))
    if family in GATHER:
        parts += [_table_2_1(family, groups, sweep), _table_2_2(family, groups, sweep)]
    if (family in GATHER or family.endswith("Block")) and any(
            g.config.get("algo") in ("ppo", "hippo") for g in groups):
        parts.append(_claims_box("thesis_001_fig_2_3"))
    if family in METAWORLD:
        parts.append(_mw_section(family, groups))
    if any(base_preset(g.preset).startswith("vmpo-ant-replay") for g in groups):
        parts.append(_claims_box("thesis_003_fig_5_1"))
    parts.append("</section>")
    return "".join(p for p in parts if p)


# ---- the page ----------------------------------------------------------------------------
CSS = """
body{font:14px/1.45 system-ui,-apple-system,"Segoe UI",Roboto,sans-serif;margin:24px auto;
max-width:1100px;color:#222;padding:0 16px}
h1{font-size:22px;margin-bottom:4px}h2{font-size:18px;border-bottom:1px solid #ccc;
padding-bottom:4px;margin-top:32px}
table{border-collapse:collapse;margin:12px 0;font-size:13px}
th,td{border:1px solid #ccc;padding:3px 8px;text-align:left;vertical-align:top}
th{background:#f2f2f2}td.n{text-align:right;white-space:nowrap}
caption{caption-side:top;text-align:left;font-weight:600;padding:4px 0}
.ci{color:#666;font-size:12px}.na{color:#999}.note{color:#555;font-size:12px}
figure{margin:12px 0}figure svg{max-width:100%;height:auto;display:block}
figcaption{font-size:12px;color:#555}
.thesis{background:#f7f7fb;border-left:3px solid #88a;padding:6px 12px;margin:12px 0;
font-size:13px}.yes{color:#2a7}.no{color:#c33}code{font-size:12px}
nav a{margin-right:12px}
"""


def _manifest_html(sweep: Sweep) -> str:
    """The manifest's settings (``taskrl.sweeps.plan``'s ``sweep.json``: preset, grid, seeds,
    backend, ...) and, if it lists them, its trials with their states."""
    m = sweep.manifest
    if m is None:
        return ""
    rows = [[esc(k), esc(json.dumps(v, default=str)[:300])] for k, v in m.items()
            if k != "trials"]
    name = sweep.manifest_path.name if sweep.manifest_path else ""
    out = _table(["key", "value"], rows, "manifest", "", f"Sweep manifest ({esc(name)})")
    trials = m.get("trials")
    if isinstance(trials, list) and trials and all(isinstance(t, dict) for t in trials):
        cols = ["name", "state", "seed", "params", "attempts", "node", "env_steps",
                "eval_return", "error"]
        cols = [c for c in cols if any(c in t for t in trials)]
        trows = [[esc(json.dumps(t[c], default=str) if isinstance(t.get(c), dict | list)
                      else ("–" if t.get(c) is None else t.get(c))) for c in cols]
                 for t in trials]
        states = [str(t.get("state")) for t in trials]
        summary = ", ".join(f"{states.count(s)} {s}" for s in dict.fromkeys(states))
        out += ("<details><summary>Trials in the manifest: " + esc(summary) + "</summary>"
                + _table(cols, trows, "trials", "", "Trials as the sweep driver last recorded "
                         "them") + "</details>")
    return out


def _runs_table(sweep: Sweep) -> str:
    names = labels(sweep.curves)
    rows = []
    for c in sorted(sweep.curves, key=lambda c: (family_of(c), names[c.run_dir], c.seed)):
        rel = c.run_dir.relative_to(sweep.root) if c.run_dir.is_relative_to(sweep.root) \
            else c.run_dir
        rows.append([esc(rel), esc(family_of(c)), esc(names[c.run_dir]), str(c.seed),
                     str(len(c.steps)), str(int(c.steps[-1])), _num(float(c.returns[-1]))])
    for d in sweep.no_evals:
        rel = d.relative_to(sweep.root) if d.is_relative_to(sweep.root) else d
        rows.append([esc(rel), "–", "–", "–", "0", "–", "no evaluation yet"])
    return ("<details><summary>Runs</summary>"
            + _table(["run dir", "family", "label", "seed", "evaluations", "last eval step",
                      "last eval return"], rows, "runs", "", "Every run in this sweep")
            + "</details>")


def render_sweep(sweep: Sweep) -> str:
    """The page of one sweep, as a string."""
    import matplotlib

    if not sweep.curves:
        raise TaskRLError(f"{sweep.root}: the runs hold no evaluations yet; train longer than "
                          "eval_every")
    families = group_families(sweep.curves)
    with matplotlib.rc_context({"svg.hashsalt": "taskrl-report", "svg.fonttype": "none"}):
        sections = [family_section(f, gs, sweep, i) for i, (f, gs) in enumerate(families.items())]
    nav = "".join(f"<a href='#fam-{_slug(f)}'>{esc(f)}</a>" for f in families)
    n_runs = len(sweep.curves) + len(sweep.no_evals)
    head = (f"<h1>taskrl report: {esc(sweep.name)}</h1><p class=note>{esc(sweep.root)} · "
            f"{n_runs} runs · {len(families)} env famil{'y' if len(families) == 1 else 'ies'} · "
            f"generated {time.strftime('%Y-%m-%d %H:%M:%S UTC', time.gmtime())}</p>"
            f"<nav>{nav}</nav>")
    method = (f"<h2>Method</h2><p class=note>Curves: each seed's eval return (or success) "
              "interpolated onto the union of the seeds' eval steps up to the end of the "
              f"shortest seed; mean over seeds with a {CONFIDENCE:.0%} percentile-bootstrap band "
              f"({BAND_RESAMPLES} resamples of the seeds, <code>scipy.stats.bootstrap</code>, "
              "seeded). Final: each seed's last evaluation. IQM: the interquartile mean (mean of "
              "the middle 50 % of runs × tasks, Agarwal et al. 2021) with a stratified percentile "
              f"bootstrap interval ({IQM_RESAMPLES} resamples; runs resampled within each task), "
              f"shown with ≥ {MIN_IQM_SEEDS} seeds. Thesis numbers: "
              "<code>taskrl/report/thesis_numbers.yaml</code>, which cites each.</p>")
    return ("<!DOCTYPE html><html lang=en><head><meta charset=utf-8>"
            f"<meta name=viewport content='width=device-width'><title>taskrl report: "
            f"{esc(sweep.name)}</title><style>{CSS}</style></head><body>{head}"
            f"{_manifest_html(sweep)}{_runs_table(sweep)}{''.join(sections)}{method}"
            "</body></html>\n")


def _check_out(out_dir: Path, sweeps: Sequence[Sweep]) -> None:
    out = out_dir.resolve()
    for s in sweeps:
        for d in [c.run_dir for c in s.curves] + s.no_evals:
            if out.is_relative_to(d.resolve()):
                raise TaskRLError(f"--out {out_dir} is inside the run directory {d}; reports "
                                  "never write into run dirs, pick another --out")


def write_html_reports(paths: Sequence[Path], out_dir: Path,
                       extra: Iterable[Path] = (), force: bool = False) -> list[Path]:
    """One ``<sweep name>.html`` per path in ``out_dir``; returns the files written. A page
    already there is replaced only with ``force``."""
    from taskrl.outputs import refuse_overwrite

    extra = list(extra)
    sweeps = [load_sweep(Path(p), extra) for p in paths]
    _check_out(out_dir, sweeps)
    names = [s.name for s in sweeps]
    if len(set(names)) < len(names):
        names = [f"{s.root.resolve().parent.name}_{s.name}" for s in sweeps]
    if len(set(names)) < len(names):
        names = [f"{n}_{i}" for i, n in enumerate(names)]
    refuse_overwrite([out_dir / f"{_slug(n)}.html" for n in names], force, "taskrl report --html")
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    for s, n in zip(sweeps, names, strict=True):
        path = out_dir / f"{_slug(n)}.html"
        try:
            path.write_text(render_sweep(s), encoding="utf-8")
        except OSError as exc:
            raise TaskRLError(f"cannot write {path}: {exc.strerror or exc}; pass another --out"
                              ) from None
        written.append(path)
    return written
