"""HiPPO with pretrained skills vs fixed skills vs HiPPO from scratch vs flat PPO vs
Option-Critic (thesis 001 Fig 2.6, issue 14 item 6), equal env steps, on one env.

Per seed: DIAYN pre-trains 6 skills in the env's wall-free variant (``diayn-<env>-quick``,
``--pretrain-steps``); then every method trains for ``--steps`` env steps on the env with the
centre-of-mass velocity penalty (the Fig 2.6 env, :mod:`taskrl.presets.hippo_baselines`):

* ``hippo-finetune``: HiPPO fine-tuning the seed's DIAYN skills (``hippo-finetune-<env>-quick``);
* ``hippo-fixedskills``: a PPO manager over the same skills held fixed;
* ``hippo-scratch``: HiPPO from random skills (``hippo-<env>-quick`` on the same env);
* ``ppo``: flat PPO (``ppo-<env>-quick``, same env);
* ``oc``: Option-Critic (``oc-<env>-quick``, same env);
* ``mlsh-finetune``: MLSH's schedule from the seed's DIAYN skills (``mlsh-finetune-<env>-quick``:
  a new wall layout and a fresh manager every 60 iterations, 20 of them manager-only).

Writes ``benchmarks/results/hippo_compare.{json,md}`` (``--quick``: ``hippo_compare_quick``, a
few thousand steps and one seed: a check that the pipeline runs, not a result). The JSON gives
per method ``final_return`` (mean ± std over seeds of the last evaluation, deterministic policy),
``start_return`` (the evaluation at step 0), ``final_train_return`` (the stochastic policy's
training episodes in the last 10 % of the run: on the sparse Block envs the deterministic
evaluation can read 0 while training episodes clear walls) and, for the HiPPO methods,
``hippo_improvement_over_start`` (final − start per seed, mean ± std: the evidence that it
learned); the eval curves per method (mean ± std) in ``results/hippo_compare/<env>.png``.

    python benchmarks/hippo_compare.py --quick
    python benchmarks/hippo_compare.py  # HalfCheetah Block, 2M steps, 3 seeds: ≈ 90 min
    python benchmarks/hippo_compare.py --steps 4000000 --extend  # the same runs on to 4M
    python benchmarks/hippo_compare.py --env hopperblock
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from taskrl.presets import get_preset
from taskrl.presets.hippo_baselines import penalised
from taskrl.report import write_report
from taskrl.run import read_metrics

sys.path.insert(0, str(Path(__file__).parent))
from _results import RESULTS_DIR, write_results
from _runs import needs_steps, resume_command, run_queue, train_command

METHODS = {
    "hippo-finetune": ("hippo-finetune-{env}-quick", "HiPPO fine-tuning DIAYN skills"),
    "hippo-fixedskills": ("hippo-fixedskills-{env}-quick", "PPO manager, fixed DIAYN skills"),
    "hippo-scratch": ("hippo-{env}-quick", "HiPPO from scratch"),
    "ppo": ("ppo-{env}-quick", "flat PPO"),
    "oc": ("oc-{env}-quick", "Option-Critic"),
    "mlsh-finetune": ("mlsh-finetune-{env}-quick", "MLSH schedule from the DIAYN skills"),
}
PRETRAINED = ("hippo-finetune", "hippo-fixedskills", "mlsh-finetune")
"""Methods that start from the seed's DIAYN skills."""
HIPPO_METHODS = ("hippo-finetune", "hippo-fixedskills", "hippo-scratch")
TRAIN_TAIL = 0.1
"""Share of the run (by env steps) whose training episodes make the final train return."""


def eval_returns(run_dir: Path) -> tuple[list[int], list[float]]:
    rows = [r for r in read_metrics(run_dir) if "eval_return" in r]
    return [int(r["env_steps"]) for r in rows], [float(r["eval_return"]) for r in rows]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--env", default="halfcheetahblock",
                   choices=["hopperblock", "halfcheetahblock", "antgather", "snakegather"])
    p.add_argument("--steps", type=int, default=2_000_000, help="env steps per method")
    p.add_argument("--pretrain-steps", type=int, default=500_000, help="DIAYN env steps")
    p.add_argument("--seeds", type=int, default=3)
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("--workers", type=int, default=0, help="sampler worker processes per run")
    p.add_argument("--methods", default=",".join(METHODS))
    p.add_argument("--quick", action="store_true",
                   help="4096 steps, 1 seed, 100-step episodes: does the pipeline run?")
    p.add_argument("--root", default=None)
    p.add_argument("--extend", action="store_true",
                   help=("resume started runs that end before --steps (killed, or trained to a "
                         "smaller --steps) on to --steps; their eval_every stays the first one's"))
    args = p.parse_args()
    if args.quick:
        args.steps, args.pretrain_steps, args.seeds = 4096, 4096, 1
    name = "hippo_compare_quick" if args.quick else "hippo_compare"
    root = Path(args.root or f"runs/bench-{name}-{args.env}")
    methods = [m for m in args.methods.split(",") if m]
    base_env = get_preset(f"hippo-{args.env}-quick").env.split(":")[0]
    horizon = 100 if args.quick else (500 if "Gather" in base_env else None)
    env = penalised(base_env, horizon)
    every = max(args.steps // 10, 1)
    common = [f"total_steps={args.steps}", f"eval_every={every}",
              f"checkpoint_every={max(args.steps // 5, 1)}", f"sampler_workers={args.workers}",
              f"eval_episodes={1 if args.quick else 5}"]
    t0 = time.time()
    diayn = f"diayn-{args.env}-quick"
    diayn_env = get_preset(diayn).env
    if horizon is not None:
        key = "max_episode_steps" if "Gather" in base_env else "horizon"
        diayn_env = ",".join(x for x in diayn_env.split(",") if not x.startswith(key))
        diayn_env += f",{key}={horizon}"
    pre = [train_command(diayn, s, [f"env={diayn_env}", f"total_steps={args.pretrain_steps}",
                                    f"eval_every={max(args.pretrain_steps // 5, 1)}",
                                    f"checkpoint_every={max(args.pretrain_steps // 5, 1)}",
                                    f"sampler_workers={args.workers}"],
                         root / "diayn" / f"seed{s}")
           for s in range(args.seeds) if not (root / "diayn" / f"seed{s}" / "checkpoints").exists()]
    run_queue(pre, args.jobs)
    todo = []
    for s in range(args.seeds):
        for m in methods:
            run_dir = root / m / f"seed{s}"
            if (run_dir / "checkpoints").exists():
                continue
            extra = [f"env={env}"]
            if m in PRETRAINED:
                extra.append(f"skills_from={root / 'diayn' / f'seed{s}'}")
            todo.append(train_command(METHODS[m][0].format(env=args.env), s, [*common, *extra],
                                      run_dir))
    if args.extend:
        todo += [resume_command(d, args.steps) for s in range(args.seeds) for m in methods
                 if needs_steps(d := root / m / f"seed{s}", args.steps)]
    run_queue(todo, args.jobs)
    cmd = " ".join(["python benchmarks/hippo_compare.py", *sys.argv[1:]])
    res, lines = summarise(root, methods, args.seeds, args.env)
    res = {"env": env, "seeds": args.seeds, "env_steps": args.steps,
           "pretrain_env_steps": args.pretrain_steps, "quick": args.quick,
           "runs_trained_by_this_invocation": len(pre) + len(todo),
           "wall_clock_s_of_this_invocation": round(time.time() - t0, 1),
           "command": cmd, **res}
    lines = [(f"`{cmd}`: {env}, {args.seeds} seed(s), {args.steps} env steps per method "
              f"after {args.pretrain_steps} DIAYN steps. Eval = deterministic policy; train = "
              f"the stochastic policy's episodes, mean of the last {TRAIN_TAIL:.0%} of "
              f"training."), "", *lines]
    write_results(name, res, lines)
    write_report([root / m for m in methods], RESULTS_DIR / name)
    print("\n".join(lines))


def _mean_std(x: np.ndarray) -> dict[str, float]:
    return {"mean": float(x.mean()), "std": float(x.std())}


def final_train_return(run_dir: Path) -> float:
    """Mean return of the training episodes (stochastic policy) logged in the last
    :data:`TRAIN_TAIL` of the run's env steps; NaN if none ended there."""
    metrics = read_metrics(run_dir)
    last = max((int(r["env_steps"]) for r in metrics), default=0)
    tail = [float(r["train_return"]) for r in metrics
            if "train_return" in r and r["env_steps"] >= (1 - TRAIN_TAIL) * last]
    return float(np.mean(tail)) if tail else float("nan")


def summarise(root: Path, methods: list[str], seeds: int, env_key: str) -> tuple[dict, list[str]]:
    """Per method: final and step-0 deterministic eval returns (mean ± std over seeds, per seed),
    the final train return, the eval curves, and for the HiPPO methods
    ``hippo_improvement_over_start`` (final − step-0 eval per seed, mean ± std)."""
    lines = [("| method | final eval return (mean ± std) | eval at step 0 | final − start | "
              "final train return (mean ± std) |"), "|---|---|---|---|---|"]
    out: dict = {"methods": {}}
    for m in methods:
        runs = [root / m / f"seed{s}" for s in range(seeds)]
        curves = [eval_returns(r) if (r / "metrics.jsonl").exists() else ([], []) for r in runs]
        for r, c in zip(runs, curves, strict=True):
            if not c[1]:
                raise SystemExit(f"{r} has no evaluation yet: train it (run this script again)")
        final = np.array([c[1][-1] for c in curves])
        start = np.array([c[1][0] for c in curves])
        train = np.array([final_train_return(r) for r in runs])
        gain = final - start
        entry = {"description": METHODS[m][1], "preset": METHODS[m][0].format(env=env_key),
                 "final_return": _mean_std(final), "final_return_per_seed": final.tolist(),
                 "final_env_steps": [c[0][-1] for c in curves],
                 "start_return": _mean_std(start),
                 "final_train_return": _mean_std(train),
                 "final_train_return_per_seed": train.tolist(),
                 "eval_curves": [{"env_steps": c[0], "eval_return": c[1]} for c in curves]}
        if m in HIPPO_METHODS:
            entry["hippo_improvement_over_start"] = _mean_std(gain)
        out["methods"][m] = entry
        lines.append(f"| {METHODS[m][1]} (`{m}`) | {final.mean():.2f} ± {final.std():.2f} | "
                     f"{start.mean():.2f} | {gain.mean():+.2f} ± {gain.std():.2f} | "
                     f"{train.mean():.2f} ± {train.std():.2f} |")
    return out, lines


if __name__ == "__main__":
    main()
