"""Sample efficiency of Generalized Hindsight on the point task families (thesis 001, Fig 3.4a/b).

Per env, every strategy (PointTrajectory: none, random, advantage, air; PointReacher: also her)
trains ``--seeds`` seeds as one vectorised group
(:func:`taskrl.trainers.hindsight_vectorized.run_vectorized`: all seeds in one program, one
ordinary run dir per seed), at the original settings (docs/originals.md: PointTrajectory 400-300 nets,
batch 128, 100 updates per 75 env steps; PointReacher 300-300-300, batch 256, 100 updates per 20
steps, replay 2000; rlkit's initialisation ``rlkit_init=true``; evaluation on the presets' 500
fixed random tasks) to the presets' budgets (30k / 20k env steps; ``--steps`` overrides).
Writes ``benchmarks/results/gh_point.json`` (per env and strategy ``final_return_mean``,
``final_return_ci95`` — a Student-t 95 % interval over seeds — and
``steps_fraction_to_none_final``: the eval step at which the strategy's mean curve first reaches
None's final mean, over None's final step), ``gh_point.md`` and one learning-curve PNG per env
under ``benchmarks/results/gh_point/`` (drawn from the JSON). Groups already trained are resumed
or skipped, so a killed invocation continues where it stopped; a group whose run dirs are not on
this machine (they are not in git) keeps its row of the results file, marked with that entry's
date, where that entry has the same settings and seeds. ``--envs PointTrajectory`` runs one env: its entry
in the JSON is replaced and the other env's entry is kept, each entry with its own settings,
seeds, date and wall-clock.

Cost on 2 CPU cores: about 1000 CPU-seconds per PointReacher seed per 10k env steps (the
vectorised group does not make the updates cheaper on CPU: benchmarks/gh_vectorized.py), so
PointReacher's 5 seeds x 5 strategies x 20k steps take about 9-10 hours (a group trains
160-200 env steps a minute alone on this 2-core AMD EPYC, 2026-12-20); PointTrajectory's
(cheaper updates, 1.3 per env step) 5 seeds x 4 strategies x 20k steps took 91 min
(2026-12-19); on one GPU the seeds of a group share the device (``jax.vmap``).

    python benchmarks/gh_point.py                 # full (hours; see above)
    python benchmarks/gh_point.py --seeds 10
    python benchmarks/gh_point.py --envs PointTrajectory --steps 20000   # 91 min
    python benchmarks/gh_point.py --quick         # 2 seeds, tiny budget: checks the script runs
    python benchmarks/gh_point.py --envs PointReacher --groups none,advantage,advantage-k10 \
        --variant advantage-k10=advantage:n_candidates=10     # an ablation beside the figure

A *variant* (``--variant NAME=STRATEGY:key=value,...``) is one more group: the strategy's
preset with extra overrides, trained at the same settings into ``ROOT/ENV/NAME`` and reported
as its own row. ``--groups`` picks which groups this invocation trains (default: the env's
strategies, then the variants); the summary covers every group present under ``ROOT/ENV``
that is a strategy or a named variant.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
from scipy import stats

from taskrl.report import aggregate, find_run_dirs, load_curves
from taskrl.run import read_metrics
from taskrl.trainers.hindsight_vectorized import AXIS_FILE, run_vectorized

sys.path.insert(0, str(Path(__file__).parent))
from _results import RESULTS_DIR as RESULTS
from _results import marked_kept, previous_results, write_results

STRATEGIES = {
    "PointTrajectory": ("none", "random", "advantage", "air"),
    "PointReacher": ("none", "advantage", "air", "her", "random"),
}
"""Order of training: on PointReacher (about 2 h a group on 2 cores) the groups that answer the
open questions first — None, then advantage (does it degrade?), AIR, HER, random."""
SETTINGS = {
    "PointTrajectory": ("gh-pointtrajectory", ["rlkit_init=true"]),
    "PointReacher": ("gh-pointreacher", ["rlkit_init=true"]),
}
LATE_EVALS = 5
"""``last5_eval_mean``: the mean curve averaged over its last LATE_EVALS evaluations, a final
value less at the mercy of one evaluation's swing than ``final_return_mean``."""
QUICK = ["total_steps=200", "warmup_steps=100", "eval_every=100", "updates_per_loop=5",
         "hidden=32,32", "cache_size=20", "eval_tasks=50", "rlkit_init=true"]


def steps_to_reach(steps: np.ndarray, mean: np.ndarray, target: float) -> float | None:
    """First eval step at which the mean curve reaches ``target`` (None if never)."""
    hit = np.nonzero(mean >= target)[0]
    return float(steps[hit[0]]) if hit.size else None


def ci95(x: np.ndarray) -> list[float] | None:
    """Student-t 95 % confidence interval of the mean of ``x`` (None for one value)."""
    if len(x) < 2:
        return None
    half = stats.t.ppf(0.975, len(x) - 1) * x.std(ddof=1) / np.sqrt(len(x))
    return [float(x.mean() - half), float(x.mean() + half)]


def overrides_for(env: str, quick: bool, steps: int | None) -> list[str]:
    base = QUICK if quick else SETTINGS[env][1]
    return [*base, f"total_steps={steps}"] if steps and not quick else list(base)


Variant = tuple[str, list[str]]
"""A variant group: (strategy, extra overrides)."""


def parse_variant(text: str) -> tuple[str, Variant]:
    """``NAME=STRATEGY:key=value,key=value`` → ``(NAME, (STRATEGY, ["key=value", ...]))``;
    a one-line error (SystemExit) for anything else."""
    name, sep, rest = text.partition("=")
    strategy, _, extra = rest.partition(":")
    overrides = [o for o in extra.split(",") if o]
    known = {s for ss in STRATEGIES.values() for s in ss}
    if not sep or not name or strategy not in known or any("=" not in o for o in overrides):
        raise SystemExit(f"--variant {text!r}: expected NAME=STRATEGY:key=value,... with "
                         f"STRATEGY one of {', '.join(sorted(known))}")
    if name in known:
        raise SystemExit(f"--variant {text!r}: the name {name!r} is a strategy's; pick another")
    return name, (strategy, overrides)


def groups_of(env: str, variants: dict[str, Variant]) -> dict[str, Variant]:
    """The env's groups in training order: its strategies (no extra overrides), then the
    variants of strategies it has."""
    out: dict[str, Variant] = {s: (s, []) for s in STRATEGIES[env]}
    out.update({n: v for n, v in variants.items() if v[0] in STRATEGIES[env]})
    return out


def run_env(root: Path, env: str, seeds: int, quick: bool, steps: int | None,
            groups: dict[str, Variant], only: list[str] | None = None) -> None:
    prefix = SETTINGS[env][0]
    for name, (strategy, extra) in groups.items():
        if only is not None and name not in only:
            continue
        print(f"{env} {name}: {seeds} seeds vectorised", flush=True)
        run_vectorized(f"{prefix}-{strategy}", list(range(seeds)), root / env / name,
                       [*overrides_for(env, quick, steps), *extra])


def seed_axis(group_dir: Path) -> str | None:
    """The seed axis a group's updates ran on (``vectorized.json`` of its run dirs; None for
    groups trained before it was recorded)."""
    axes = set()
    for f in sorted(group_dir.glob(f"seed*/{AXIS_FILE}")):
        axes.add(json.loads(f.read_text())["seed_axis"])
    return ",".join(sorted(axes)) or None


def group_train_s(group_dir: Path) -> float:
    """A vectorised group's training time from its kept rows (so it survives resumes): per
    loop the group's collect + update time (in every seed's row; seed 0's counted) plus every
    seed's own relabeling; evaluations and checkpoints not included."""
    rows = {d.name: read_metrics(d) for d in sorted(group_dir.glob("seed*"))
            if (d / "metrics.jsonl").is_file()}
    if not rows:
        return 0.0
    first = rows[min(rows)]
    shared = sum(r.get("time/collect_s", 0.0) + r.get("time/update_s", 0.0) for r in first)
    return float(shared + sum(r.get("time/relabel_s", 0.0) for rs in rows.values() for r in rs))


def kept_rows(previous_entry: dict | None, seeds: int, settings: list[str]) -> dict[str, dict]:
    """Rows of the results file's entry for this env that may stand in for groups whose run dirs
    are not on this machine (a new machine; the run dirs are not in git): only when that entry
    was trained at the same settings and seed count, each row marked with the entry's date."""
    if not previous_entry or previous_entry.get("seeds") != seeds \
            or previous_entry.get("settings") != settings:
        return {}
    return marked_kept(previous_entry.get("strategies") or {}, previous_entry.get("date"))


def summarise_env(root: Path, env: str, seeds: int, wall_s: float, quick: bool,
                  steps: int | None, command: str, groups: dict[str, Variant] | None = None,
                  kept: dict[str, dict] | None = None) -> dict:
    """One env's entry: its settings, seeds, date and wall-clock, the groups without a dir yet
    (``groups_not_trained``) and those whose curves end before None's (``groups_in_progress``:
    their last eval step; no row), and per group present (the strategies, then the variants) the
    final return (mean, 95 % CI, std, per seed), the mean curve and the steps to None's final.
    Each group is read from its own dir; a group with no dir keeps its row from ``kept``
    (:func:`kept_rows`, marked ``kept_from``). Without a None group (neither a dir nor a kept
    row) the steps to None's final are None."""
    groups = groups_of(env, {}) if groups is None else groups
    kept = kept or {}
    by = {name: load_curves(find_run_dirs([root / env / name])) for name in groups
          if (root / env / name).is_dir()}
    if "none" in by:
        none_steps, none_mean, _ = aggregate(by["none"])
    elif "none" in kept:
        none_steps = np.array(kept["none"]["curve_steps"])
        none_mean = np.array(kept["none"]["curve_mean"])
    else:
        none_steps = none_mean = None
    budget = none_steps[-1] if none_steps is not None else max(
        [float(aggregate(g)[0][-1]) for g in by.values()]
        + [float(r["final_env_steps"]) for r in kept.values()], default=0.0)
    strategies, in_progress = {}, {}
    for s in groups:
        if s not in by:
            if s in kept:
                strategies[s] = kept[s]
            continue
        group = by[s]
        steps_s, mean, std = aggregate(group)
        if steps_s[-1] < budget:  # still training (or killed early): no row yet
            in_progress[s] = int(steps_s[-1])
            continue
        finals = np.array([c.returns[-1] for c in group])
        reach = None if none_mean is None else steps_to_reach(steps_s, mean, float(none_mean[-1]))
        frac = None if reach is None else reach / float(none_steps[-1])
        strategies[s] = {
            "final_return_mean": float(finals.mean()), "final_return_ci95": ci95(finals),
            "final_return_std": float(finals.std(ddof=1)) if len(finals) > 1 else None,
            "final_returns": finals.tolist(), "final_env_steps": int(steps_s[-1]),
            "steps_to_reach_none_final": reach, "steps_fraction_to_none_final": frac,
            "curve_steps": steps_s.tolist(), "curve_mean": mean.tolist(),
            "curve_std": std.tolist(), "seed_axis": seed_axis(root / env / s),
            "group_train_s": round(group_train_s(root / env / s), 1),
        }
        if groups[s][1]:
            strategies[s].update({"strategy": groups[s][0], "overrides": groups[s][1]})
    for row in strategies.values():  # single evaluations swing (PointReacher: ±0.5 per seed)
        row["last5_eval_mean"] = float(np.mean(row["curve_mean"][-LATE_EVALS:]))
    return {"seeds": seeds, "settings": [SETTINGS[env][0], *overrides_for(env, quick, steps)],
            "groups_not_trained": [n for n in groups if n not in by and n not in strategies],
            "groups_in_progress": in_progress,
            "wall_clock_s": round(wall_s, 1),
            "train_s_all_groups": round(sum(r.get("group_train_s", 0.0)
                                          for r in strategies.values()), 1),
            "date": time.strftime("%Y-%m-%d"),
            "command": command, "strategies": strategies}


OLD_KEYS = {"final_eval_return_mean": "final_return_mean",
            "final_eval_return_std": "final_return_std",
            "fraction_of_none_steps": "steps_fraction_to_none_final"}
"""Key names of the results file before per-env entries (2026-12-13), and what they are now."""


def merged(previous: dict | None, new_envs: dict, quick: bool) -> dict:
    """The results file: the envs just run, and the previous file's other envs as they were
    (an entry in the old one-settings-for-all layout gets that layout's settings attached)."""
    envs: dict = {}
    for env, entry in ((previous or {}).get("envs") or {}).items():
        if env in new_envs:
            continue
        if "strategies" not in entry:  # old layout: strategies at the entry's top level
            entry = {s: {OLD_KEYS.get(k, k): v for k, v in r.items()} for s, r in entry.items()}
            entry = {"seeds": previous.get("seeds"),
                     "settings": (previous.get("settings") or {}).get(env),
                     "wall_clock_s": previous.get("wall_clock_s"), "date": previous.get("date"),
                     "command": previous.get("command"), "strategies": entry}
        envs[env] = entry
    envs.update(new_envs)
    return {"quick": quick, "envs": {env: envs[env] for env in SETTINGS if env in envs}}


def markdown(res: dict) -> str:
    header = ("| env | strategy | final eval return (mean, 95 % CI) | mean of the last 5 evals | "
              "env steps to reach None's final | fraction of None's steps |")
    lines = []
    for env, entry in res["envs"].items():
        wall = entry.get("wall_clock_s")
        wall = "?" if wall is None else f"{wall / 60:.1f} min"
        if entry.get("train_s_all_groups") is not None:  # survives resumed invocations
            wall += f" (this invocation; training time of all groups {entry['train_s_all_groups'] / 60:.1f} min)"
        settings = " ".join(entry.get("settings") or [])
        lines.append(f"{env}: {entry.get('seeds')} seeds, `{settings}`, {entry.get('date')}, "
                     f"wall-clock {wall}, command `{entry.get('command')}`.")
        if entry.get("groups_not_trained"):  # a figure still being trained: say what is missing
            lines[-1] += (f" **Not trained yet: {', '.join(entry['groups_not_trained'])}** "
                          "(the figure is incomplete).")
        kept = {r["kept_from"] for r in entry["strategies"].values() if r.get("kept_from")}
        if kept:
            lines[-1] += (" Rows marked * are kept from the results file of "
                          f"{', '.join(sorted(kept))} (their run dirs are not on this machine).")
        if entry.get("groups_in_progress"):
            lines[-1] += " In progress (no row yet): " + ", ".join(
                f"{g} at {n} env steps" for g, n in entry["groups_in_progress"].items()) + "."
    lines += ["", header, "|---|---|---|---|---|---|"]
    for env, entry in res["envs"].items():
        for s, r in entry["strategies"].items():
            frac = r["steps_fraction_to_none_final"]
            if frac is None:
                frac = "never" if "none" in entry["strategies"] else "— (no None group)"
            else:
                frac = f"{frac:.2f}"
            reach = r["steps_to_reach_none_final"]
            reach = "—" if reach is None else int(reach)
            ci = r.get("final_return_ci95")
            if ci is None and r.get("final_return_std") is not None:
                ci = f"± {r['final_return_std']:.2f} (std)"
            elif ci is None:
                ci = "—"
            else:
                ci = f"[{ci[0]:.2f}, {ci[1]:.2f}]"
            mark = " *" if r.get("kept_from") else ""
            late = r.get("last5_eval_mean")
            late = "—" if late is None else f"{late:.2f}"
            lines.append(f"| {env} | {s}{mark} | {r['final_return_mean']:.2f} {ci} | {late} | "
                         f"{reach} | {frac} |")
    return "\n".join(lines) + "\n"


def plot_env(env: str, entry: dict, png: Path) -> Path:
    """The env's learning curves from its results entry (a line per row, mean ± std over
    seeds), so kept rows are drawn as well as the groups trained on this machine."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    for s, r in entry["strategies"].items():
        steps, mean, std = (np.array(r[k]) for k in ("curve_steps", "curve_mean", "curve_std"))
        mark = f", {r['kept_from']}" if r.get("kept_from") else ""
        ax.plot(steps, mean, label=f"{s} (n={len(r['final_returns'])}{mark})")
        ax.fill_between(steps, mean - std, mean + std, alpha=0.2)
    ax.set_xlabel("environment steps")
    ax.set_ylabel("eval return (mean ± std over seeds)")
    ax.set_title(env)
    ax.legend()
    fig.tight_layout()
    png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(png, dpi=110)
    plt.close(fig)
    return png


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--seeds", type=int, default=5)
    p.add_argument("--steps", type=int, default=None,
                   help="total env steps of every run (default: the presets', 30k / 20k)")
    p.add_argument("--envs", nargs="+", choices=list(SETTINGS), default=list(SETTINGS),
                   help="which envs to run (the others' entries in the JSON are kept)")
    p.add_argument("--root", default="runs/bench-gh_point")
    p.add_argument("--variant", action="append", default=[], metavar="NAME=STRATEGY:k=v,...",
                   help="an extra group: a strategy with extra overrides (repeatable)")
    p.add_argument("--groups", default=None,
                   help="comma-separated groups to train now (default: all of the env's)")
    p.add_argument("--quick", action="store_true")
    args = p.parse_args()
    variants = dict(parse_variant(v) for v in args.variant)
    only = None if args.groups is None else [g for g in args.groups.split(",") if g]
    seeds = 2 if args.quick else args.seeds
    root = Path(args.root + ("-quick" if args.quick else ""))
    name = "gh_point_quick" if args.quick else "gh_point"
    command = " ".join(["python benchmarks/gh_point.py", *sys.argv[1:]])
    previous = previous_results(name)
    new_envs = {}
    for env in args.envs:
        t0 = time.time()
        groups = groups_of(env, variants)
        if only is not None and not set(only) & set(groups):
            raise SystemExit(f"--groups {args.groups}: none of them is a group of {env} "
                             f"({', '.join(groups)})")
        run_env(root, env, seeds, args.quick, args.steps, groups, only)
        settings = [SETTINGS[env][0], *overrides_for(env, args.quick, args.steps)]
        kept = kept_rows(((previous or {}).get("envs") or {}).get(env), seeds, settings)
        new_envs[env] = summarise_env(root, env, seeds, time.time() - t0, args.quick,
                                      args.steps, command, groups, kept)
    res = merged(previous, new_envs, args.quick)
    write_results(name, res, markdown(res))
    for env in args.envs:
        plot_env(env, res["envs"][env], RESULTS / name / f"{env}.png")
    print(markdown(res))


if __name__ == "__main__":
    main()
