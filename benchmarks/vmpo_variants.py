"""V-MPO on a Gym task, one change at a time: which settings let it learn at PPO's pace?

Every variant (``--variant NAME=key=value,key=value``; the preset itself is ``control``) trains
``--seeds`` seeds of ``--preset`` for ``--steps`` env steps, as ordinary run dirs
``ROOT/NAME/seedK`` on the local sweep backend (finished runs are reused, unfinished ones
resumed). Per variant, from each run's ``metrics.jsonl``:

- ``final_returns`` (each seed's last deterministic evaluation), their mean and standard error,
  and ``mean_eval_return`` (each seed's evaluations averaged over the run, then over seeds);
- after the first 10 % of training, the learner's means: ``kl_sigma_over_eps`` (KL_Σ / ε_Σ,
  thesis 003 Eq. 2.10-2.11: ≤ 1 when the covariance bound holds), ``kl_mu_over_eps`` (KL_μ /
  ε_μ), the E-step's effective sample size 1 / Σ ψ² over |D̃|, the policy's std;
- the multipliers η, α_μ, α_Σ at 10 %, 50 % and 100 % of training (their trajectories).

With ``per_dim_kl`` the logged KLs are means over action dimensions, each against its own
ε, so the ratio reads the same. Writes ``benchmarks/results/<--name>.{json,md}``.

    python benchmarks/vmpo_variants.py --preset vmpo-hopper --steps 1000000 --seeds 5 \\
        --variant rr16=replay_ratio=16 --variant gae=gae_lambda=0.95 \\
        --variant sigma1000=alpha_sigma_init=1000 --variant perdim=per_dim_kl=true

A 1M-step Hopper run takes 2-5 min on this machine (2 cores), so 5 seeds × 5 variants is
1-2 hours at ``--jobs 2``.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from _results import RESULTS_DIR, command_line, made_by, md_table, previous_results, write_results
from _runs import needs_steps, resume_command, run_queue, train_command

from taskrl.run import load_config, read_metrics

WARMUP_FRACTION = 0.1
"""The learner means skip the first 10 % of training (the multipliers' transient)."""
TRAJECTORY_AT = (0.1, 0.5, 1.0)


def parse_variant(text: str) -> tuple[str, list[str]]:
    """``NAME=key=value,key=value`` → ``(NAME, ["key=value", ...])`` (one-line SystemExit)."""
    name, sep, rest = text.partition("=")
    overrides = [o for o in rest.split(",") if o]
    if not sep or not name or name == "control" or not overrides \
            or any("=" not in o for o in overrides):
        raise SystemExit(f"--variant {text!r}: expected NAME=key=value[,key=value...] with a "
                         "NAME other than 'control'")
    return name, overrides


def run_settings(steps: int, eval_every: int) -> list[str]:
    return [f"total_steps={steps}", f"eval_every={eval_every}",
            f"checkpoint_every={max(eval_every, steps // 10)}"]


def _at(rows: list[dict[str, Any]], key: str, step: float) -> float | None:
    """``key`` of the last row at or before ``step`` that has it."""
    vals = [r[key] for r in rows if key in r and r["env_steps"] <= step]
    return float(vals[-1]) if vals else None


def constraint_ratios(rows: list[dict[str, Any]], total_steps: int, eps_alpha_sigma: float,
                      eps_alpha_mu: float) -> dict[str, float | None]:
    """KL_Σ / ε_Σ and KL_μ / ε_μ (thesis 003 Eq. 2.10-2.11), the E-step's effective sample
    size over |D̃| and the policy std: means over the learner rows of ``metrics.jsonl`` after
    the first 10 % of ``total_steps`` (None where a run logged none)."""
    late = [r for r in rows if r["env_steps"] > WARMUP_FRACTION * total_steps and "kl_cov" in r]

    def mean(key: str) -> float | None:
        vals = [r[key] for r in late if key in r]
        return float(np.mean(vals)) if vals else None

    kl_cov, kl_mu, ess, top = mean("kl_cov"), mean("kl_mean"), mean("e_step_ess"), mean("top_count")
    return {
        "kl_sigma_over_eps": None if kl_cov is None else kl_cov / eps_alpha_sigma,
        "kl_mu_over_eps": None if kl_mu is None else kl_mu / eps_alpha_mu,
        "e_step_ess_fraction": None if ess is None or not top else ess / top,
        "policy_std": mean("policy_std"),
    }


def summarise_run(run_dir: Path) -> dict[str, Any]:
    """One run's final and mean eval return and its learner's means after the first 10 %."""
    cfg = load_config(run_dir)
    rows = read_metrics(run_dir)
    total = cfg.total_steps
    evals = [r["eval_return"] for r in rows if "eval_return" in r]
    return {
        "final_return": float(evals[-1]), "mean_eval_return": float(np.mean(evals)),
        **constraint_ratios(rows, total, cfg.eps_alpha_sigma, cfg.eps_alpha_mu),
        "multipliers": {k: [_at(rows, k, f * total) for f in TRAJECTORY_AT]
                        for k in ("eta", "alpha_mu", "alpha_sigma")},
        "env_steps": int(rows[-1]["env_steps"]),
    }


def summarise(root: Path, variants: dict[str, list[str]], steps: int,
              seeds: int, first_seed: int = 0) -> dict[str, Any]:
    """Each variant over seeds ``first_seed`` … ``first_seed + seeds`` − 1 (a variant's dir may
    hold more, e.g. a control linked in from a 10-seed run: the rows compare the same seeds)."""
    out = {}
    for name, extra in variants.items():
        dirs = [root / name / f"seed{k}" for k in range(first_seed, first_seed + seeds)]
        runs = [summarise_run(d) for d in dirs
                if (d / "config.yaml").exists() and read_metrics(d)
                and read_metrics(d)[-1]["env_steps"] >= steps]
        if not runs:
            continue
        finals = np.array([r["final_return"] for r in runs])
        means = np.array([r["mean_eval_return"] for r in runs])

        def avg(key: str, runs: list[dict[str, Any]] = runs) -> float | None:
            vals = [r[key] for r in runs if r[key] is not None]
            return float(np.mean(vals)) if vals else None

        out[name] = {
            "overrides": extra, "seeds": len(runs), "final_returns": finals.tolist(),
            "final_return_mean": float(finals.mean()),
            "final_return_se": (float(finals.std(ddof=1) / np.sqrt(len(finals)))
                                if len(finals) > 1 else None),
            "mean_eval_return": float(means.mean()),
            "kl_sigma_over_eps": avg("kl_sigma_over_eps"),
            "kl_mu_over_eps": avg("kl_mu_over_eps"),
            "e_step_ess_fraction": avg("e_step_ess_fraction"), "policy_std": avg("policy_std"),
            "multipliers": {k: [float(np.mean([r["multipliers"][k][i] for r in runs
                                               if r["multipliers"][k][i] is not None]))
                                for i in range(len(TRAJECTORY_AT))]
                            for k in ("eta", "alpha_mu", "alpha_sigma")},
            "runs": runs,
        }
    return out


def markdown(res: dict[str, Any]) -> str:
    def num(x: float | None, fmt: str = ".2f") -> str:
        return "—" if x is None else format(x, fmt)

    rows = []
    for name, v in res["variants"].items():
        se = "" if v["final_return_se"] is None else f" ± {v['final_return_se']:.0f}"
        m = v["multipliers"]
        rows.append([f"`{name}`" + (f" ({', '.join(v['overrides'])})" if v["overrides"] else ""),
                     str(v["seeds"]), f"{v['final_return_mean']:.0f}{se}",
                     f"{v['mean_eval_return']:.0f}", num(v["kl_sigma_over_eps"], ".1f"),
                     num(v["kl_mu_over_eps"]), num(v["e_step_ess_fraction"]),
                     num(v["policy_std"]),
                     " → ".join(num(x, ".3g") for x in m["alpha_sigma"]),
                     " → ".join(num(x, ".3g") for x in m["eta"])])
    seeds = res.get("seeds")
    which = f"seeds {seeds[0]}-{seeds[-1]}, " if seeds else ""
    head = (f"{res['preset']}, {which}{res['total_steps']} env steps, evaluations every "
            f"{res['eval_every']}; learner means after the first 10 % of training; "
            f"multipliers at 10 / 50 / 100 %. `{res['command']}`, {res['date']}, "
            f"wall-clock {res['wall_clock_s'] / 60:.1f} min.\n\n")
    return head + md_table(["variant", "seeds", "final eval return (mean ± s.e.)",
                            "mean eval return over the run", "KL_Σ / ε_Σ", "KL_μ / ε_μ",
                            "E-step ESS / |D̃|", "policy std", "α_Σ", "η"], rows)


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--preset", default="vmpo-hopper")
    p.add_argument("--steps", type=int, default=1_000_000)
    p.add_argument("--eval-every", type=int, default=100_000)
    p.add_argument("--seeds", type=int, default=5)
    p.add_argument("--first-seed", type=int, default=0,
                   help="seeds first-seed … first-seed + seeds − 1 (held-out seeds for a check)")
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("--variant", action="append", default=[], metavar="NAME=k=v,...")
    p.add_argument("--root", default="runs/bench-vmpo_variants")
    p.add_argument("--name", default="vmpo_variants")
    p.add_argument("--out-dir", default=None, help="results dir (default benchmarks/results)")
    args = p.parse_args(argv)
    variants = {"control": [], **dict(parse_variant(v) for v in args.variant)}
    root = Path(args.root)
    base = run_settings(args.steps, args.eval_every)
    trials = []
    if args.first_seed < 0:
        raise SystemExit(f"--first-seed {args.first_seed}: give a seed ≥ 0")
    seeds = range(args.first_seed, args.first_seed + args.seeds)
    for seed in seeds:  # seed-major: an interrupted invocation stays comparable
        for name, extra in variants.items():
            run_dir = root / name / f"seed{seed}"
            if needs_steps(run_dir, args.steps):
                trials.append(resume_command(run_dir))
            elif not (run_dir / "config.yaml").exists():
                trials.append(train_command(args.preset, seed, [*base, *extra], run_dir))
    t0 = time.time()
    print(f"{len(trials)} runs to train, {args.jobs} at a time", flush=True)
    run_queue(trials, args.jobs)
    res = {"preset": args.preset, "total_steps": args.steps, "eval_every": args.eval_every,
           "seeds": list(seeds),
           "command": command_line(), "date": time.strftime("%Y-%m-%d"),
           "wall_clock_s": round(time.time() - t0, 1),
           "variants": summarise(root, variants, args.steps, args.seeds, args.first_seed)}
    previous = previous_results(args.name, Path(args.out_dir) if args.out_dir else RESULTS_DIR)
    if not trials and previous:  # a new summary of the runs an earlier invocation trained
        res["wall_clock_s"] = previous["wall_clock_s"]
        res["summary_of_runs_made_by"] = made_by(previous)
    if args.out_dir:
        write_results(args.name, res, markdown(res), out_dir=Path(args.out_dir))
    else:
        write_results(args.name, res, markdown(res))
    print(markdown(res))


if __name__ == "__main__":
    main()
