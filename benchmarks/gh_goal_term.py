"""PointReacher's goal term, dense 0.2 − d against the original code's sparse s·exp(−d²/0.08²):
which one shows thesis 001 Fig 3.4b's ordering (AIR / advantage ahead of None, random, HER)?

Every strategy trains ``--seeds`` seeds on each goal term, as ordinary run dirs on the local
sweep backend, at one of two settings:

* ``--settings quickstart``: the ``quickstart`` preset (128-128 nets, 40 updates per 20 env
  steps, 8000 env steps) with ``relabeler=S`` and ``env=PointReacher`` / ``PointReacher:sparse=1``;
* ``--settings original``: the ``gh-pointreacher-S`` / ``gh-pointreacher-sparse-S`` presets
  (the original code's SAC settings, rlkit's initialisation) at ``--steps`` env steps.

Per (goal term, strategy): the final eval return of each seed (``final_returns``, the mean over
the preset's 500 fixed eval tasks), their mean, standard error and Student-t 95 % interval, the
margin over None in standard errors of the difference (Welch), the mean of the last 5 evals and
the fraction of None's env steps the mean curve takes to reach None's final mean. Writes
``benchmarks/results/gh_goal_term.json`` (one entry per settings, the other kept) and ``.md``.
Finished runs are skipped and unfinished ones resumed, so a killed invocation continues.

    python benchmarks/gh_goal_term.py --settings quickstart --seeds 5          # ~1 h, 2 cores
    python benchmarks/gh_goal_term.py --settings original --steps 5000 \\
        --strategies none,advantage,air --goal-terms sparse
    python benchmarks/gh_goal_term.py --settings original --steps 5000 --seeds 3 \\
        --goal-terms sparse --strategies advantage,air --extra own_candidate=true
    python benchmarks/gh_goal_term.py --settings original --steps 5000 --seeds 5 \\
        --goal-terms sparse --jobs 2 --name gh_goal_term_sparse_5seeds   # Fig 3.4b, 5 seeds

``--extra key=value`` (repeatable) adds overrides to every run of the invocation: its entry in
the JSON is named ``<settings> key=value ...`` (runs under ``ROOT/<that name>``), beside the plain
one, and its rows are compared with the plain entry's None where it trains no None of its own.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from _results import command_line, previous_results, write_results
from _runs import needs_steps, resume_command, run_queue, train_command
from gh_point import LATE_EVALS, ci95, steps_to_reach

from taskrl.report import aggregate, find_run_dirs, load_curves
from taskrl.report.stats import margin_in_se
from taskrl.run import read_metrics

GOAL_TERMS = {"dense": "PointReacher", "sparse": "PointReacher:sparse=1"}
STRATEGIES = ("none", "random", "her", "advantage", "air")


def trial_args(settings: str, term: str, strategy: str,
               steps: int | None) -> tuple[str, list[str]]:
    """The preset and overrides of one (settings, goal term, strategy) group."""
    extra = [] if steps is None else [f"total_steps={steps}"]
    if settings == "quickstart":
        return "quickstart", [f"relabeler={strategy}", f"env={GOAL_TERMS[term]}", *extra]
    prefix = "gh-pointreacher" if term == "dense" else "gh-pointreacher-sparse"
    return f"{prefix}-{strategy}", ["rlkit_init=true", *extra]


def budget(settings: str, steps: int | None) -> int:
    from taskrl.presets import get_preset

    return steps or get_preset("quickstart" if settings == "quickstart"
                               else "gh-pointreacher-none").total_steps


def entry_name(settings: str, extra: list[str]) -> str:
    """The results entry (and run folder) of a settings with ``--extra`` overrides."""
    return " ".join([settings, *extra])


def run_groups(root: Path, settings: str, terms: list[str], strategies: list[str], seeds: int,
               steps: int | None, jobs: int, extra: list[str] | None = None) -> None:
    total = budget(settings, steps)
    trials = []
    for s in range(seeds):  # seed-major: an interrupted invocation leaves every group comparable
        for term in terms:
            for strategy in strategies:
                run_dir = (root / entry_name(settings, extra or []).replace(" ", "_") / term
                           / strategy / f"seed{s}")
                if needs_steps(run_dir, total):
                    trials.append(resume_command(run_dir))
                elif not (run_dir / "config.yaml").exists():
                    preset, overrides = trial_args(settings, term, strategy, steps)
                    trials.append(train_command(preset, s, [*overrides, *(extra or [])],
                                                run_dir))
    print(f"{len(trials)} runs to train, {jobs} at a time", flush=True)
    run_queue(trials, jobs)


def summarise(root: Path, settings: str, terms: list[str], strategies: list[str],
              steps: int | None, extra: list[str] | None = None) -> dict:
    """Per goal term and strategy: the finals over seeds and their comparison with None (the
    plain settings' None where an ``--extra`` invocation trains none of its own)."""
    total = budget(settings, steps)
    folder = entry_name(settings, extra or []).replace(" ", "_")

    def finished(path: Path) -> list:
        if not path.is_dir():
            return []
        dirs = [d for d in find_run_dirs([path])
                if read_metrics(d) and read_metrics(d)[-1]["env_steps"] >= total]
        return load_curves(dirs) if dirs else []

    out: dict[str, dict] = {}
    for term in terms:
        rows: dict[str, dict] = {}
        curves = {s: c for s in strategies if (c := finished(root / folder / term / s))}
        none = curves.get("none") or finished(root / settings / term / "none") or None
        none_finals = None if none is None else np.array([c.returns[-1] for c in none])
        none_steps, none_mean, _ = aggregate(none) if none is not None else (None, None, None)
        for strategy, group in curves.items():
            steps_s, mean, std = aggregate(group)
            finals = np.array([c.returns[-1] for c in group])
            se = float(finals.std(ddof=1) / np.sqrt(len(finals))) if len(finals) > 1 else None
            shares = [r["relabel/own_task_share"] for c in group for r in read_metrics(c.run_dir)
                      if "relabel/own_task_share" in r]
            row = {"final_returns": finals.tolist(), "seeds": [c.seed for c in group],
                   # how often a relabeled copy's task is the trajectory's own (E2: with
                   # own_candidate=true the original code stores such a copy once)
                   "own_task_share": float(np.mean(shares)) if shares else None,
                   "final_return_mean": float(finals.mean()), "final_return_se": se,
                   "final_return_ci95": ci95(finals),
                   "last5_eval_mean": float(np.mean(mean[-LATE_EVALS:])),
                   "curve_steps": steps_s.tolist(), "curve_mean": mean.tolist(),
                   "curve_std": std.tolist()}
            if none_finals is not None and group is not none and len(finals) > 1 \
                    and len(none_finals) > 1:
                row["margin_vs_none"], row["margin_vs_none_in_se"] = margin_in_se(finals,
                                                                                  none_finals)
                reach = steps_to_reach(steps_s, mean, float(none_mean[-1]))
                row["steps_fraction_to_none_final"] = (None if reach is None
                                                       else reach / float(none_steps[-1]))
            rows[strategy] = row
        out[term] = rows
    return out


def markdown(res: dict) -> str:
    lines = []
    for settings, entry in res["settings"].items():
        title = (f"### {settings}: {entry['seeds']} seeds, {entry['total_steps']} env steps, "
                 f"{entry['date']}, wall-clock {entry['wall_clock_s'] / 60:.1f} min "
                 f"(`{entry['command']}`)")
        header = ("| goal term | strategy | final eval return (mean ± s.e.) | 95 % CI | "
                  "margin vs None (s.e. of the difference) | last 5 evals | fraction of None's "
                  "steps to None's final |")
        lines += ["", title, "", header, "|---|---|---|---|---|---|---|"]
        for term, rows in entry["goal_terms"].items():
            for strategy, r in rows.items():
                se = "" if r["final_return_se"] is None else f" ± {r['final_return_se']:.2f}"
                ci = r["final_return_ci95"]
                ci = "—" if ci is None else f"[{ci[0]:.2f}, {ci[1]:.2f}]"
                m = r.get("margin_vs_none_in_se")
                margin = "—" if m is None else f"{r['margin_vs_none']:+.2f} ({m:+.1f})"
                frac = r.get("steps_fraction_to_none_final", "—")
                frac = "never" if frac is None else (frac if isinstance(frac, str)
                                                     else f"{frac:.2f}")
                lines.append(f"| {term} | {strategy} (n={len(r['final_returns'])}) | "
                             f"{r['final_return_mean']:.2f}{se} | {ci} | {margin} | "
                             f"{r['last5_eval_mean']:.2f} | {frac} |")
    return "\n".join(lines).lstrip("\n") + "\n"


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--settings", choices=("quickstart", "original"), default="quickstart")
    p.add_argument("--seeds", type=int, default=5)
    p.add_argument("--steps", type=int, default=None,
                   help="env steps per run (default: the preset's, 8000 / 20000)")
    p.add_argument("--strategies", default=",".join(STRATEGIES))
    p.add_argument("--goal-terms", default="dense,sparse")
    p.add_argument("--jobs", type=int, default=1)
    p.add_argument("--root", default="runs/bench-gh_goal_term")
    p.add_argument("--extra", action="append", default=[], metavar="key=value",
                   help="overrides for every run (an entry of its own)")
    p.add_argument("--name", default="gh_goal_term",
                   help="results file (default gh_goal_term; another name keeps that file's "
                   "entries apart, e.g. a 5-seed rerun of one goal term)")
    args = p.parse_args()
    strategies = [s for s in args.strategies.split(",") if s]
    terms = [t for t in args.goal_terms.split(",") if t]
    bad = [s for s in strategies if s not in STRATEGIES] + [t for t in terms
                                                            if t not in GOAL_TERMS]
    if bad:
        raise SystemExit(f"unknown strategy or goal term {bad}; strategies: "
                         f"{', '.join(STRATEGIES)}; goal terms: {', '.join(GOAL_TERMS)}")
    root = Path(args.root)
    t0 = time.time()
    run_groups(root, args.settings, terms, strategies, args.seeds, args.steps, args.jobs,
               args.extra)
    previous = previous_results(args.name) or {}
    entries = dict(previous.get("settings") or {})
    entries[entry_name(args.settings, args.extra)] = {
        "seeds": args.seeds, "total_steps": budget(args.settings, args.steps),
        "strategies": strategies, "date": time.strftime("%Y-%m-%d"),
        "wall_clock_s": round(time.time() - t0, 1), "command": command_line(),
        "extra": args.extra,
        "goal_terms": summarise(root, args.settings, terms, strategies, args.steps, args.extra),
    }
    res = {"settings": entries}
    write_results(args.name, res, markdown(res))
    print(markdown(res))


if __name__ == "__main__":
    main()
