"""Sample efficiency of Generalized Hindsight on HalfCheetahMultiObjective and AntDirection
(thesis 001, Fig 3.4 d, e; issue 12 item 3).

3 seeds × {none, random, advantage, air} on both families, run as ``taskrl train`` trials of the
``gh-<family>-<strategy>`` presets (the original SAC settings: 256-256, batch 256, γ 0.99, 100
updates per 1000 env steps, replay 1e6, K = 100, N = 500, 25 fixed eval tasks) with a budget
of ``TOTAL_STEPS`` env steps, evaluated every ``EVAL_EVERY``. Writes
``benchmarks/results/gh_mujoco.json``, ``gh_mujoco.md`` and learning-curve PNGs under
``benchmarks/results/gh_mujoco/``.

JSON, per family and strategy: ``final_eval_return_mean`` / ``_std`` (over seeds, of each run's
last evaluation), ``steps_to_reach_none_final`` (first eval step at which the strategy's mean
curve reaches None's final mean return) and ``steps_fraction_to_none_final`` (that ÷ None's
budget; the thesis reports as few as 0.2; None if never reached), the mean curve, and
``relabel_fraction_of_train_time`` (the relabeler's share of collect + relabel + update time, from
the runs' ``time/*`` metrics).

Budget: 150k env steps per run, evaluation every 15k, sized to about an hour with 2 jobs on 2
idle cores. Measured CPU time (all threads) per 1000 env steps at the preset settings: HalfCheetah
≈ 1.0 s for every strategy, Ant ≈ 1.2 s and ≈ 2.3 s with AIR (Ant's reward is not linear in z;
AIR uses its compact reward inputs); one evaluation (25 × 1000 steps) ≈ 2.5 s / 8 s. Total
≈ 6300 CPU-s + checkpoints ≈ 1 h on 2 cores. 150k is 15 % of the presets' 1M steps and far
below the thesis' curves, so this measures early learning only.

    python benchmarks/gh_mujoco.py            # full (about an hour on 2 idle cores)
    python benchmarks/gh_mujoco.py --quick    # 1 seed, 200-step episodes, tiny nets: runs?
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from taskrl.report import aggregate, find_run_dirs, load_curves, write_report
from taskrl.run import read_metrics

sys.path.insert(0, str(Path(__file__).parent))
from _results import RESULTS_DIR as RESULTS
from _results import Recorder, md_table
from _runs import resume_command, run_queue, train_command

STRATEGIES = ("none", "random", "advantage", "air")
FAMILIES = {"HalfCheetahMultiObjective": "gh-halfcheetahmultiobjective",
            "AntDirection": "gh-antdirection"}
TOTAL_STEPS, EVAL_EVERY = 150_000, 15_000
FULL = [f"total_steps={TOTAL_STEPS}", f"eval_every={EVAL_EVERY}", "checkpoint_every=50000",
        f"replay_size={2 * TOTAL_STEPS}"]
"""``replay_size`` = what 150k steps store (original + one relabeled copy), so nothing is evicted
(as with the preset's 1e6) but checkpoints are 3x smaller (an Ant 1e6 buffer is ~0.9 GB)."""
QUICK = ["total_steps=1200", "steps_per_loop=200", "warmup_steps=400", "eval_every=600",
         "checkpoint_every=1200", "updates_per_loop=5", "hidden=32,32", "cache_size=10",
         "n_candidates=10", "replay_size=10000"]
"""Smoke test: episodes of 200 steps (the env option ``horizon``), tiny nets and caches."""


def overrides(env: str, quick: bool) -> list[str]:
    return [f"env={env}:horizon=200", *QUICK] if quick else FULL


def steps_to_reach(steps: np.ndarray, mean: np.ndarray, target: float) -> float | None:
    """First eval step at which the mean curve reaches ``target`` (None if never)."""
    hit = np.nonzero(mean >= target)[0]
    return float(steps[hit[0]]) if hit.size else None


def _finished(run_dir: Path) -> bool:
    """The run's log reached its budget (``total_steps`` in its config)."""
    import yaml

    total = yaml.safe_load((run_dir / "config.yaml").read_text()).get("total_steps")
    steps = [row.get("env_steps", 0) for row in read_metrics(run_dir)]
    return bool(steps) and total is not None and max(steps) >= total


def run_all(root: Path, seeds: int, jobs: int, quick: bool) -> None:
    trials = []
    for env, prefix in FAMILIES.items():
        for strategy in STRATEGIES:
            for seed in range(seeds):
                run_dir = root / env / strategy / f"seed{seed}"
                if not (run_dir / "config.yaml").exists():
                    trials.append(train_command(f"{prefix}-{strategy}", seed,
                                                overrides(env, quick), run_dir))
                elif not _finished(run_dir):  # interrupted: `taskrl resume` continues exactly
                    # from its newest checkpoint (from scratch if it has none); never redone
                    trials.append(resume_command(run_dir))
    run_queue(trials, jobs)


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


def summarise(root: Path, seeds: int, wall_s: float, quick: bool) -> dict:
    out: dict = {"seeds": seeds, "strategies": list(STRATEGIES), "quick": quick,
                 "wall_clock_s": round(wall_s, 1),
                 "overrides": {env: overrides(env, quick) for env in FAMILIES}, "envs": {}}
    for env in FAMILIES:
        dirs = find_run_dirs([root / env])
        curves = load_curves(dirs)
        by = {s: [c for c in curves if c.label == s] for s in STRATEGIES}
        none_steps, none_mean, _ = aggregate(by["none"])
        none_final, none_budget = float(none_mean[-1]), float(none_steps[-1])
        env_out = {}
        for s, group in by.items():
            steps, mean, std = aggregate(group)
            finals = np.array([c.returns[-1] for c in group])
            reach = steps_to_reach(steps, mean, none_final)
            env_out[s] = {
                "final_eval_return_mean": float(finals.mean()),
                "final_eval_return_std": float(finals.std()),
                "final_env_steps": int(steps[-1]),
                "steps_to_reach_none_final": reach,
                "steps_fraction_to_none_final": None if reach is None else reach / none_budget,
                "relabel_fraction_of_train_time": relabel_fraction(
                    [d for d in dirs if d.parent.name == s]),
                "curve_steps": steps.tolist(), "curve_mean": mean.tolist(),
                "curve_std": std.tolist(),
            }
        out["envs"][env] = env_out
    return out


def markdown(res: dict) -> str:
    rows = []
    for env, by in res["envs"].items():
        for s, r in by.items():
            frac = r["steps_fraction_to_none_final"]
            share = r["relabel_fraction_of_train_time"]
            final = f"{r['final_eval_return_mean']:.1f} ± {r['final_eval_return_std']:.1f}"
            rows.append((env, s, final,
                         "—" if r["steps_to_reach_none_final"] is None
                         else int(r["steps_to_reach_none_final"]),
                         "never" if frac is None else f"{frac:.2f}",
                         "—" if share is None else f"{share:.3f}"))
    intro = (f"Seeds: {res['seeds']}{' (quick smoke test: not a result)' if res['quick'] else ''}"
             f"; wall-clock {res['wall_clock_s'] / 60:.1f} min. Final = each run's last "
             "evaluation (deterministic policy, 25 fixed tasks), mean ± std over seeds.")
    table = md_table(("env", "strategy", "final eval return", "env steps to reach None's final",
                      "steps_fraction_to_none_final", "relabel share of train time"), rows)
    return f"{intro}\n\n{table}\n"


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--seeds", type=int, default=3)
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("--root", default="runs/bench-gh_mujoco")
    p.add_argument("--quick", action="store_true")
    args = p.parse_args()
    name = "gh_mujoco_quick" if args.quick else "gh_mujoco"
    rec = Recorder(name)
    seeds = 1 if args.quick else args.seeds
    root = Path(args.root + ("-quick" if args.quick else ""))
    t0 = time.time()
    run_all(root, seeds, args.jobs, args.quick)
    res = summarise(root, seeds, time.time() - t0, args.quick)
    rec.write(res, markdown(res))
    write_report([root], RESULTS / name)
    print(markdown(res))


if __name__ == "__main__":
    main()
