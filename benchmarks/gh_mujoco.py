"""Sample efficiency of Generalized Hindsight on HalfCheetahMultiObjective and AntDirection
(thesis 001, Fig 3.4 d, e), and on Fetch with energy / safety (Fig 3.4 c, ``--families Fetch``).

``--seeds`` seeds × {none, random, advantage, air} (``--strategies``; her too on Fetch) on
``--families`` (default the two locomotion families), run as ``taskrl train``
trials of the ``gh-<family>-<strategy>`` presets (the original SAC settings: 256-256, batch 256,
γ 0.99, 100 updates per 1000 env steps, K = 100, N = 500, 25 fixed eval tasks) for ``--steps``
env steps, evaluated every ``--steps / 10``. Every setting that differs from the presets is in
``overrides()`` and in the JSON: the budget, the schedule, ``replay_size`` (what the budget
stores, original + one relabeled copy, so nothing is evicted) and ``own_candidate``
(``--own-candidate``; default false, the thesis' K fresh candidates; true: the original code's
layout, the trajectory's own task among them), and any ``--set KEY=VALUE`` (repeatable, last, so
it wins). Writes ``benchmarks/results/<--name>.{json,md}``
and learning-curve PNGs under ``benchmarks/results/<--name>/``.

JSON, per family and strategy: ``final_returns`` (each seed's last evaluation),
``final_eval_return_mean`` / ``_std``, ``margin_vs_none`` and ``margin_vs_none_in_se`` (in
standard errors of the difference of the finals; the issue's goal is ≥ +2),
``mean_over_run_returns`` (each seed's mean eval return over its evaluations after the untrained
one: how fast it learned), their mean and ``mean_over_run_margin_vs_none_in_se``,
``steps_to_reach_none_final`` (first eval step at which the strategy's mean curve reaches
None's final mean return) and ``steps_fraction_to_none_final`` (that ÷ None's budget; the
thesis reports as few as 0.2; None if never reached), the mean curve and each seed's evaluations
(``eval_returns_by_seed``),
``relabel_fraction_of_train_time``, and for AntDirection ``final_direction_velocity``: the
torso's velocity along the commanded direction, averaged over the evaluation episodes' steps
(``AntDirection.step_metrics``): positive when the policies run where they are told, ≈ 0 for
policies that only stand and collect the alive bonus, with ``direction_velocity_by_eval`` (each
seed's value at every evaluation) and ``peak_direction_velocity`` (each seed's largest), and
for every strategy but None the margins of both over None's in standard errors of the
difference (``final_`` / ``peak_direction_velocity_margin_vs_none_in_se``). Run
again on finished runs, the script only summarises them anew: the wall-clock is the earlier
invocation's, which ``summary_of_runs_made_by`` names (command, date, commit). Run with a larger
``--steps`` on runs made with the same settings otherwise (the schedule and ``replay_size`` then
given with ``--set``), it trains them on to the new budget (``taskrl resume RUN total_steps=N``);
with other settings it stops with a one-line error naming the fields that differ.

Budget (measured CPU time, all threads, per 1000 env steps at the preset settings: HalfCheetah
≈ 1.0 s for every strategy, Ant ≈ 1.2 s and ≈ 2.3 s with AIR; one evaluation, 25 × 1000 steps,
≈ 2.5 s / 8 s): the default 450k steps × 5 seeds × 8 runs is ≈ 25 000 CPU-s, about 3.5 hours
on 2 idle cores (``--families`` runs one family: HalfCheetah ≈ 1.5 h, Ant ≈ 2 h).

    python benchmarks/gh_mujoco.py                                  # 5 seeds × 450k
    python benchmarks/gh_mujoco.py --families AntDirection --seeds 5
    python benchmarks/gh_mujoco.py --families HalfCheetahMultiObjective \
        --strategies none,advantage,air --name gh_mujoco_halfcheetah_450k  # ≈ 1.1 h
    python benchmarks/gh_mujoco.py --steps 150000 --seeds 3 --own-candidate true --name gh_mujoco
                                                                    # the earlier 150k run
    python benchmarks/gh_mujoco.py --families AntDirection --strategies none,advantage \
        --steps 450000 --set updates_per_loop=1000 --set eval_every=15000 \
        --set checkpoint_every=50000 --name gh_ant_u1000_450k_5seeds
                                     # AntDirection at one update per env step, fresh runs
                                     # (≈ 54 core-minutes a run here); with --root at the 150k
                                     # runs of gh_ant_u1000_150k_5seeds and --set
                                     # replay_size=300000 it trains those on instead
    python benchmarks/gh_mujoco.py --families Fetch --strategies none,her,air --steps 50000 \
        --seeds 3 --name gh_fetch_50k                               # Fig 3.4c
    python benchmarks/gh_mujoco.py --quick    # 1 seed, 200-step episodes, tiny nets: runs?
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from taskrl.report import aggregate, find_run_dirs, load_curves, write_report
from taskrl.report.stats import margin_in_se
from taskrl.run import read_metrics

sys.path.insert(0, str(Path(__file__).parent))
from _results import RESULTS_DIR as RESULTS
from _results import Recorder, made_by, md_table, previous_results
from _runs import check_same_settings, resume_command, run_queue, train_command

STRATEGIES = ("none", "random", "her", "advantage", "air")
DEFAULT_STRATEGIES = ("none", "random", "advantage", "air")
FAMILIES = {"HalfCheetahMultiObjective": "gh-halfcheetahmultiobjective",
            "AntDirection": "gh-antdirection", "Fetch": "gh-fetch"}
DEFAULT_FAMILIES = ("HalfCheetahMultiObjective", "AntDirection")
HER_FAMILIES = ("Fetch",)
"""Families with a goal part in z, so HER has something to relabel (``gh-fetch-her``)."""
QUICK = ["total_steps=1200", "steps_per_loop=200", "warmup_steps=400", "eval_every=600",
         "checkpoint_every=1200", "updates_per_loop=5", "hidden=32,32", "cache_size=10",
         "n_candidates=10", "replay_size=10000"]
"""Smoke test: episodes of 200 steps (the env option ``horizon``), tiny nets and caches."""


def overrides(env: str, steps: int, own_candidate: bool, quick: bool,
              extra: list[str] = ()) -> list[str]:
    """Every setting of a run besides its preset (module docstring); ``extra`` (``--set``)
    last, so it wins."""
    own = f"own_candidate={str(own_candidate).lower()}"
    if quick:
        return [f"env={env}:horizon=200", *QUICK, own, *extra]
    every = max(1000, steps // 10)
    return [f"total_steps={steps}", f"eval_every={every}",
            f"checkpoint_every={max(every, steps // 3)}", f"replay_size={2 * steps}", own,
            *extra]


def steps_to_reach(steps: np.ndarray, mean: np.ndarray, target: float) -> float | None:
    """First eval step at which the mean curve reaches ``target`` (None if never)."""
    hit = np.nonzero(mean >= target)[0]
    return float(steps[hit[0]]) if hit.size else None


def mean_over_run(returns: np.ndarray) -> float:
    """A run's mean eval return over its evaluations after the untrained one (the area under
    its learning curve per evaluation: "learns faster" in one number, less noisy than the
    final evaluation alone)."""
    return float(np.mean(returns[1:])) if len(returns) > 1 else float(returns[0])


def _budget(run_dir: Path) -> int:
    """The run's budget (``total_steps`` in its ``config.yaml``)."""
    import yaml

    return int(yaml.safe_load((run_dir / "config.yaml").read_text())["total_steps"])


def _finished(run_dir: Path, budget: int) -> bool:
    """The run's log reached ``budget`` (its ``_budget``)."""
    steps = [row.get("env_steps", 0) for row in read_metrics(run_dir)]
    return bool(steps) and max(steps) >= budget


def run_all(root: Path, families: list[str], strategies: list[str], seeds: int, jobs: int,
            settings: dict[str, list[str]]) -> int:
    """Train (or resume) every run not finished under ``root``; a run made for a smaller
    budget with the same settings trains on to the budget in ``settings`` (``taskrl resume RUN
    total_steps=N``: the same run as one trained for N from the start, since no SAC setting
    depends on the budget). The number of trials run."""
    trials = []
    for env in families:
        prefix = FAMILIES[env]
        steps = int([kv for kv in settings[env] if kv.startswith("total_steps=")][-1].split("=")[1])
        # seed by seed, every strategy of a seed before the next seed: a benchmark stopped part
        # way leaves matched seeds of every strategy, not all of None's and none of the others'
        for seed in range(seeds):
            for strategy in strategies:
                run_dir = root / env / strategy / f"seed{seed}"
                if not (run_dir / "config.yaml").exists():
                    trials.append(train_command(f"{prefix}-{strategy}", seed, settings[env],
                                                run_dir))
                elif (budget := _budget(run_dir)) < steps:
                    check_same_settings(run_dir, settings[env], "gh_mujoco", "--set")
                    trials.append(resume_command(run_dir, total_steps=steps))
                elif not _finished(run_dir, budget):  # interrupted: `taskrl resume` continues exactly
                    # from its newest checkpoint (from scratch if it has none); never redone
                    trials.append(resume_command(run_dir))
    run_queue(trials, jobs)
    return len(trials)


def relabel_fraction(run_dirs: list[Path]) -> float | None:
    """Σ time/relabel_s ÷ Σ (collect + relabel + update) over the runs' train loops."""
    relabel = total = 0.0
    for d in run_dirs:
        for row in read_metrics(d):
            if "time/relabel_s" in row:
                relabel += row["time/relabel_s"]
                total += row["time/relabel_s"] + row.get("time/collect_s", 0.0) + row.get(
                    "time/update_s", 0.0)
    return relabel / total if total > 0 else None


def metric_curve(run_dir: Path, key: str) -> list[float]:
    """A run's ``key`` at every evaluation that logged it, in order (``metrics.jsonl``)."""
    return [float(r[key]) for r in read_metrics(run_dir) if key in r]


def summarise(root: Path, families: list[str], strategies: list[str], seeds: int, wall_s: float,
              quick: bool, settings: dict[str, list[str]]) -> dict:
    out: dict = {"seeds": seeds, "strategies": list(strategies), "quick": quick,
                 "wall_clock_s": round(wall_s, 1), "overrides": settings, "envs": {}}
    wanted = {f"seed{k}" for k in range(seeds)}  # seeds 0 .. --seeds - 1, as trained
    for env in families:
        dirs = [d for d in find_run_dirs([root / env]) if d.name in wanted]
        curves = load_curves(dirs)
        by = {s: [c for c in curves if c.label == s] for s in strategies}
        none_steps, none_mean, _ = aggregate(by["none"])
        none_final, none_budget = float(none_mean[-1]), float(none_steps[-1])
        none_finals = [c.returns[-1] for c in by["none"]]
        none_over_run = [mean_over_run(c.returns) for c in by["none"]]
        velocity = {s: [v for v in (metric_curve(c.run_dir, "eval/direction_velocity")
                                    for c in group) if v] for s, group in by.items()}
        none_velocity = velocity["none"]  # AntDirection only: one read of each run's log
        env_out = {}
        for s, group in by.items():
            steps, mean, std = aggregate(group)
            finals = np.array([c.returns[-1] for c in group])
            reach = steps_to_reach(steps, mean, none_final)
            margin, margin_se = margin_in_se(finals, none_finals)
            over_run = [mean_over_run(c.returns) for c in group]
            row = {
                "final_returns": finals.tolist(), "seeds": [c.seed for c in group],
                "final_eval_return_mean": float(finals.mean()),
                "final_eval_return_std": float(finals.std()),
                "margin_vs_none": margin, "margin_vs_none_in_se": margin_se,
                "mean_over_run_returns": over_run,
                "mean_over_run_mean": float(np.mean(over_run)),
                "mean_over_run_margin_vs_none_in_se": margin_in_se(over_run, none_over_run)[1],
                "final_env_steps": int(steps[-1]),
                "steps_to_reach_none_final": reach,
                "steps_fraction_to_none_final": None if reach is None else reach / none_budget,
                "relabel_fraction_of_train_time": relabel_fraction(
                    [d for d in dirs if d.parent.name == s]),
                "eval_returns_by_seed": [np.asarray(c.returns).tolist() for c in group],
                "curve_steps": steps.tolist(), "curve_mean": mean.tolist(),
                "curve_std": std.tolist(),
            }
            by_eval = velocity[s]
            if by_eval:
                final_v, peak_v = [v[-1] for v in by_eval], [max(v) for v in by_eval]
                row["final_direction_velocity"] = final_v
                row["final_direction_velocity_mean"] = float(np.mean(final_v))
                row["direction_velocity_by_eval"] = by_eval
                row["peak_direction_velocity"] = peak_v
                if none_velocity and s != "none":
                    row["final_direction_velocity_margin_vs_none_in_se"] = margin_in_se(
                        final_v, [v[-1] for v in none_velocity])[1]
                    row["peak_direction_velocity_margin_vs_none_in_se"] = margin_in_se(
                        peak_v, [max(v) for v in none_velocity])[1]
            env_out[s] = row
        out["envs"][env] = env_out
    return out


def markdown(res: dict) -> str:
    rows = []
    for env, by in res["envs"].items():
        for s, r in by.items():
            frac = r["steps_fraction_to_none_final"]
            share = r["relabel_fraction_of_train_time"]
            final = f"{r['final_eval_return_mean']:.1f} ± {r['final_eval_return_std']:.1f}"
            margin = r.get("margin_vs_none_in_se")
            velocity = r.get("final_direction_velocity_mean")
            v_margin = r.get("final_direction_velocity_margin_vs_none_in_se")
            over = r.get("mean_over_run_margin_vs_none_in_se")
            over_run = ("—" if "mean_over_run_mean" not in r else
                        f"{r['mean_over_run_mean']:.1f}" + ("" if over is None or s == "none"
                                                           else f" ({over:+.1f})"))
            rows.append((env, s, final, "—" if margin is None or s == "none" else f"{margin:+.1f}",
                         over_run,
                         "—" if r["steps_to_reach_none_final"] is None
                         else int(r["steps_to_reach_none_final"]),
                         "never" if frac is None else f"{frac:.2f}",
                         "—" if velocity is None else f"{velocity:.2f}"
                         + ("" if v_margin is None else f" ({v_margin:+.1f})"),
                         "—" if share is None else f"{share:.3f}"))
    intro = (f"Seeds: {res['seeds']}{' (quick smoke test: not a result)' if res['quick'] else ''}"
             + ("; wall-clock not measured (this summary trained nothing)"
                if res["wall_clock_s"] is None else f"; wall-clock {res['wall_clock_s'] / 60:.1f} min")
             + ". Final = each run's last "
             "evaluation (deterministic policy, 25 fixed tasks), mean ± std over seeds.")
    table = md_table(("env", "strategy", "final eval return", "vs None (s.e.)",
                      "mean over the run (vs None, s.e.)",
                      "env steps to reach None's final", "steps_fraction_to_none_final",
                      "velocity along the commanded direction (vs None, s.e.)",
                      "relabel share of train time"),
                     rows)
    return f"{intro}\n\n{table}\n"


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--seeds", type=int, default=5)
    p.add_argument("--steps", type=int, default=450_000)
    p.add_argument("--families", default=",".join(DEFAULT_FAMILIES),
                   help=f"comma-separated subset of {', '.join(FAMILIES)}")
    p.add_argument("--strategies", default=",".join(DEFAULT_STRATEGIES),
                   help=(f"comma-separated subset of {', '.join(STRATEGIES)} (none is required; "
                         f"her only on {', '.join(HER_FAMILIES)})"))
    p.add_argument("--own-candidate", choices=("true", "false"), default="false",
                   help="the trajectory's own task among the K candidates (the original code)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="one more config override for every run (repeatable; in the JSON's "
                        "overrides), e.g. --set updates_per_loop=1000")
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("--root", default=None, help="run dirs (default runs/bench-<--name>)")
    p.add_argument("--name", default=None, help="results name (default gh_mujoco_<steps>)")
    p.add_argument("--out-dir", default=None, help="results dir (default benchmarks/results)")
    p.add_argument("--quick", action="store_true")
    args = p.parse_args(argv)
    families = [f for f in args.families.split(",") if f]
    unknown = sorted(set(families) - set(FAMILIES))
    if unknown:
        raise SystemExit(f"gh_mujoco: unknown families {unknown}; choose from {list(FAMILIES)}")
    strategies = [s for s in args.strategies.split(",") if s]
    bad = sorted(set(strategies) - set(STRATEGIES))
    if bad or "none" not in strategies:
        raise SystemExit(f"gh_mujoco: --strategies must include none and come from "
                         f"{list(STRATEGIES)} (got {args.strategies!r})")
    if "her" in strategies and set(families) - set(HER_FAMILIES):
        raise SystemExit(f"gh_mujoco: --strategies her needs --families within "
                         f"{list(HER_FAMILIES)} (HER relabels a goal; the others have none)")
    name = args.name or ("gh_mujoco_quick" if args.quick else f"gh_mujoco_{args.steps // 1000}k")
    out_dir = Path(args.out_dir) if args.out_dir else RESULTS
    rec = Recorder(name, out_dir, argv)
    seeds = 1 if args.quick else args.seeds
    root = Path(args.root or f"runs/bench-{name}")
    bad_set = [kv for kv in args.set if "=" not in kv]
    if bad_set:
        raise SystemExit(f"gh_mujoco: --set takes KEY=VALUE (got {bad_set})")
    settings = {env: overrides(env, args.steps, args.own_candidate == "true", args.quick,
                               args.set) for env in families}
    t0 = time.time()
    trained = run_all(root, families, strategies, seeds, args.jobs, settings)
    res = summarise(root, families, strategies, seeds, time.time() - t0, args.quick, settings)
    previous = previous_results(name, out_dir)
    if not trained and previous:  # a new summary of runs an earlier invocation made
        res["wall_clock_s"] = previous["wall_clock_s"]
        res["summary_of_runs_made_by"] = made_by(previous)
    elif not trained:  # the runs came from other invocations (or another name): not timed here
        res["wall_clock_s"] = None
        res["runs_trained_elsewhere"] = True
    rec.write(res, markdown(res))
    write_report([root], out_dir / name, force=True)  # this script's own outputs, like its JSON
    print(markdown(res))


if __name__ == "__main__":
    main()
