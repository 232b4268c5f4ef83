"""Thesis 003 Fig 5.1 where V-MPO learns: replay ratios at equal env steps on a Gym task.

Every ratio (``--ratios``, Algorithm 2's segments sampled per segment added) trains ``--seeds``
seeds of ``--preset`` with ``replay_ratio=R`` and nothing else changed, as ordinary run dirs
``ROOT/replayR/seedK`` on the local sweep backend (finished runs are reused, unfinished ones
resumed). Per ratio, from each seed's deterministic evaluations (``eval_every`` env steps):

- ``steps_to_threshold``: the first evaluation's env step at which the seed's eval return
  reaches ``threshold`` (default: taskrl PPO's final return at 500k env steps on the same env,
  ``pairs[--threshold-pair].final_eval_return_mean`` of benchmarks/results/parity.json); seeds
  that never reach it are counted in ``reached`` and left out of the mean;
- ``auc``: the area under the eval curve over env steps divided by the budget (the mean eval
  return over training, trapezoid rule from step 0);
- ``final``: the last evaluation's return;

each with its mean over seeds and a 95 % percentile-bootstrap interval
(:func:`taskrl.report.stats.mean_ci`), the per-seed values, and the learner steps taken; and the
learner's diagnostics (``DIAGNOSTICS``: the policy std, KL_Σ / ε_Σ and KL_μ / ε_μ after the first
10 %, α_Σ at the end).
Writes ``benchmarks/results/<--name>.{json,md}``.

    python benchmarks/vmpo_replay_ratio_gym.py --preset vmpo-hopper --ratios 1,4,16 --seeds 5
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from _results import RESULTS_DIR, Recorder, md_table
from _runs import needs_steps, resume_command, run_queue, train_command
from vmpo_variants import constraint_ratios

from taskrl.report.stats import mean_ci
from taskrl.run import load_config, read_metrics


def parity_threshold(pair: str, results: Path = RESULTS_DIR / "parity.json") -> float:
    """taskrl's final mean eval return of ``pair`` in the parity results."""
    data = json.loads(results.read_text())
    return float(data["pairs"][pair]["final_eval_return_mean"])


def seed_summary(run_dir: Path, threshold: float, budget: int) -> dict[str, Any]:
    rows = read_metrics(run_dir)
    ev = [(r["env_steps"], r["eval_return"]) for r in rows if "eval_return" in r]
    steps = np.array([s for s, _ in ev], float)
    ret = np.array([r for _, r in ev], float)
    hit = np.flatnonzero(ret >= threshold)
    auc = float(np.sum(np.diff(steps) * (ret[1:] + ret[:-1]) / 2) / budget)
    learner = [r["learner_steps"] for r in rows if "learner_steps" in r]
    out = {"steps_to_threshold": float(steps[hit[0]]) if hit.size else None, "auc": auc,
           "final": float(ret[-1]), "learner_steps": int(learner[-1]) if learner else 0}
    cfg = load_config(run_dir)
    out.update(constraint_ratios(rows, budget, cfg.eps_alpha_sigma, cfg.eps_alpha_mu))
    alpha_sigma = [r["alpha_sigma"] for r in rows if "alpha_sigma" in r]
    out["final_alpha_sigma"] = float(np.mean(alpha_sigma[-1])) if alpha_sigma else None
    return out


def summarise(seeds: list[dict[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {"per_seed": seeds,
                           "reached": sum(s["steps_to_threshold"] is not None for s in seeds)}
    for key in ("steps_to_threshold", "auc", "final"):
        vals = [s[key] for s in seeds if s[key] is not None]
        mean, low, high = mean_ci(vals) if vals else (None, None, None)
        out[key] = {"mean": mean, "ci95": [low, high], "values": [s[key] for s in seeds]}
    out["learner_steps"] = seeds[0]["learner_steps"] if seeds else 0
    for key in DIAGNOSTICS:  # the learner's means after the first 10 %, averaged over seeds
        vals = [s[key] for s in seeds if s.get(key) is not None]
        out[key] = float(np.mean(vals)) if vals else None
    return out


DIAGNOSTICS = ("kl_sigma_over_eps", "kl_mu_over_eps", "policy_std", "final_alpha_sigma")
"""Per ratio (means over seeds): KL_Σ / ε_Σ, KL_μ / ε_μ and the policy std after the first 10 %
of training (``vmpo_variants.constraint_ratios``), and α_Σ at the end."""


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--preset", default="vmpo-hopper")
    p.add_argument("--ratios", default="1,4,16")
    p.add_argument("--steps", type=int, default=1_000_000)
    p.add_argument("--eval-every", type=int, default=50_000)
    p.add_argument("--seeds", type=int, default=5)
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("--threshold", type=float, default=None,
                   help="return threshold (default: from --threshold-pair in parity.json)")
    p.add_argument("--threshold-pair", default="ppo-hopper")
    p.add_argument("--extra", action="append", default=[], metavar="key=value",
                   help="overrides for every run (the learner settings shared by all ratios)")
    p.add_argument("--root", default="runs/bench-vmpo_replay_ratio_gym")
    p.add_argument("--name", default="vmpo_replay_ratio_hopper")
    p.add_argument("--out-dir", default=None, help="results dir (default benchmarks/results)")
    args = p.parse_args(argv)
    rec = Recorder(args.name, Path(args.out_dir) if args.out_dir else RESULTS_DIR, argv)
    ratios = [float(r) for r in args.ratios.split(",")]
    threshold = args.threshold if args.threshold is not None else parity_threshold(
        args.threshold_pair)
    root = Path(args.root)
    overrides = [f"total_steps={args.steps}", f"eval_every={args.eval_every}",
                 f"checkpoint_every={max(args.eval_every, args.steps // 10)}", *args.extra]
    todo, dirs = [], {}
    for r in ratios:
        for s in range(args.seeds):
            d = root / f"replay{r:g}" / f"seed{s}"
            dirs.setdefault(r, []).append(d)
            if needs_steps(d, args.steps):
                todo.append(resume_command(d))
            elif not (d / "checkpoints").exists():
                todo.append(train_command(args.preset, s, [*overrides, f"replay_ratio={r:g}"], d))
    run_queue(todo, args.jobs)
    res: dict[str, Any] = {"preset": args.preset, "env_steps": args.steps, "seeds": args.seeds,
                           "eval_every": args.eval_every, "extra": args.extra,
                           "threshold": threshold,
                           "threshold_source": ("--threshold" if args.threshold is not None else
                                                f"parity.json {args.threshold_pair}"),
                           "runs_trained_by_this_invocation": len(todo), "ratios": {}}
    rows = []
    for r in ratios:
        summary = summarise([seed_summary(d, threshold, args.steps) for d in dirs[r]])
        res["ratios"][f"{r:g}"] = summary

        def cell(key: str, fmt: str = ".0f", summary: dict[str, Any] = summary) -> str:
            m = summary[key]
            if m["mean"] is None:
                return "—"
            return f"{m['mean']:{fmt}} [{m['ci95'][0]:{fmt}}, {m['ci95'][1]:{fmt}}]"

        rows.append([f"{r:g}", summary["learner_steps"],
                     f"{summary['reached']}/{args.seeds}", cell("steps_to_threshold"),
                     cell("auc"), cell("final"), f"{summary['policy_std']:.2f}",
                     f"{summary['kl_sigma_over_eps']:.2f}", f"{summary['final_alpha_sigma']:.3g}"])
    lines = [(f"{args.preset} at {args.steps} env steps, {args.seeds} seeds; threshold "
             f"{threshold:.0f} ({res['threshold_source']}); means over seeds with 95 % "
             "bootstrap intervals; steps to threshold over the seeds that reached it."), "",
             md_table(["replay ratio", "learner steps", "reached", "steps to threshold",
                       "AUC (mean eval return)", "final eval return", "policy std",
                       "KL_Σ / ε_Σ", "α_Σ at the end"], rows)]
    rec.write(res, lines)
    print("\n".join(lines))


if __name__ == "__main__":
    main()
