"""HiPPO with pretrained skills vs fixed skills vs HiPPO from scratch vs flat PPO vs
Option-Critic (thesis 001 Fig 2.6, issue 14 item 6), equal env steps, on one env.

Per seed: DIAYN pre-trains 6 skills in the env's wall-free variant (``diayn-<env>-quick``,
``--pretrain-steps``); then every method trains for ``--steps`` env steps on the env with the
centre-of-mass velocity penalty (the Fig 2.6 env, :mod:`taskrl.presets.hippo_baselines`):

* ``hippo-finetune``: HiPPO fine-tuning the seed's DIAYN skills (``hippo-finetune-<env>-quick``);
* ``hippo-fixedskills``: a PPO manager over the same skills held fixed;
* ``hippo-scratch``: HiPPO from random skills (``hippo-<env>-quick`` on the same env);
* ``ppo``: flat PPO (``ppo-<env>-quick``, same env);
* ``oc``: Option-Critic (``oc-<env>-quick``, same env).

Writes ``benchmarks/results/hippo_compare.{json,md}`` (``--quick``: ``hippo_compare_quick``, a
few thousand steps and one seed: a check that the pipeline runs, not a result). The JSON gives
per method ``final_return`` (mean ± std over seeds of the last evaluation, deterministic policy),
``start_return`` (the evaluation at step 0) and, for the HiPPO methods,
``hippo_improvement_over_start`` (final − start per seed, mean ± std: the evidence that it
learned).

    python benchmarks/hippo_compare.py --quick
    python benchmarks/hippo_compare.py --env hopperblock --steps 2000000 --seeds 3 --jobs 2
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from taskrl.presets import get_preset
from taskrl.presets.hippo_baselines import penalised
from taskrl.run import read_metrics

sys.path.insert(0, str(Path(__file__).parent))
from _results import write_results
from _runs import run_queue, train_command

METHODS = {
    "hippo-finetune": ("hippo-finetune-{env}-quick", "HiPPO fine-tuning DIAYN skills"),
    "hippo-fixedskills": ("hippo-fixedskills-{env}-quick", "PPO manager, fixed DIAYN skills"),
    "hippo-scratch": ("hippo-{env}-quick", "HiPPO from scratch"),
    "ppo": ("ppo-{env}-quick", "flat PPO"),
    "oc": ("oc-{env}-quick", "Option-Critic"),
}
HIPPO_METHODS = ("hippo-finetune", "hippo-fixedskills", "hippo-scratch")


def eval_returns(run_dir: Path) -> tuple[list[int], list[float]]:
    rows = [r for r in read_metrics(run_dir) if "eval_return" in r]
    return [int(r["env_steps"]) for r in rows], [float(r["eval_return"]) for r in rows]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--env", default="hopperblock",
                   choices=["hopperblock", "halfcheetahblock", "antgather", "snakegather"])
    p.add_argument("--steps", type=int, default=2_000_000, help="env steps per method")
    p.add_argument("--pretrain-steps", type=int, default=1_000_000, help="DIAYN env steps")
    p.add_argument("--seeds", type=int, default=3)
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("--workers", type=int, default=0, help="sampler worker processes per run")
    p.add_argument("--methods", default=",".join(METHODS))
    p.add_argument("--quick", action="store_true",
                   help="4096 steps, 1 seed, 100-step episodes: does the pipeline run?")
    p.add_argument("--root", default=None)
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
            if m in ("hippo-finetune", "hippo-fixedskills"):
                extra.append(f"skills_from={root / 'diayn' / f'seed{s}'}")
            todo.append(train_command(METHODS[m][0].format(env=args.env), s, [*common, *extra],
                                      run_dir))
    run_queue(todo, args.jobs)
    cmd = " ".join(["python benchmarks/hippo_compare.py", *sys.argv[1:]])
    res: dict = {"env": env, "seeds": args.seeds, "env_steps": args.steps,
                 "pretrain_env_steps": args.pretrain_steps, "quick": args.quick,
                 "runs_trained_by_this_invocation": len(pre) + len(todo),
                 "wall_clock_s_of_this_invocation": round(time.time() - t0, 1),
                 "command": cmd, "methods": {}}
    lines = [(f"`{cmd}`: {env}, {args.seeds} seed(s), {args.steps} env steps per method "
              f"after {args.pretrain_steps} DIAYN steps. Eval = deterministic policy."), "",
             "| method | final eval return (mean ± std) | eval at step 0 | final − start |",
             "|---|---|---|---|"]
    for m in methods:
        runs = [root / m / f"seed{s}" for s in range(args.seeds)]
        curves = [eval_returns(r) for r in runs]
        final = np.array([c[1][-1] for c in curves])
        start = np.array([c[1][0] for c in curves])
        entry = {"description": METHODS[m][1], "preset": METHODS[m][0].format(env=args.env),
                 "final_return": {"mean": float(final.mean()), "std": float(final.std())},
                 "final_return_per_seed": final.tolist(),
                 "start_return": {"mean": float(start.mean()), "std": float(start.std())},
                 "eval_curves": [{"env_steps": c[0], "eval_return": c[1]} for c in curves]}
        gain = final - start
        if m in HIPPO_METHODS:
            entry["hippo_improvement_over_start"] = {"mean": float(gain.mean()),
                                                     "std": float(gain.std())}
        res["methods"][m] = entry
        lines.append(f"| {METHODS[m][1]} (`{m}`) | {final.mean():.2f} ± {final.std():.2f} | "
                     f"{start.mean():.2f} | {gain.mean():+.2f} ± {gain.std():.2f} |")
    write_results(name, res, lines)
    print("\n".join(lines))


if __name__ == "__main__":
    main()
