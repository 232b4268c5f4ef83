"""ML10 with demonstrations vs rewards only (thesis 003, Fig 5.3 / 5.4) at a budget of this machine.

Presets ``ml10-demo-quick`` and ``ml10-rewards-quick`` × ``--seeds`` seeds, each trained for
``--steps`` env steps (agent steps, as the thesis counts them) as local ``taskrl train``
processes, ``--jobs`` at a time (a demo and a rewards run side by side, so both see the same
CPU contention). Every evaluation plays 10 episodes per split (train: one per ML10 train
class; test: two per test class, fixed goals) of 3 trials with the stochastic policy
(``VMPOTrainer.evaluate_instruction``). Reports average trial success on train and test tasks
over training (mean ± std over seeds), and at the last evaluation the success and steps until
success per trial index (Fig 5.4). The thesis trains for 4e8 env steps; at this budget
absolute numbers are expected to be near zero; the point is a correct, comparable curve.

Writes ``benchmarks/results/ml10_quick.{json,md,png}`` (plus ``ml10_quick/`` with
``taskrl.report``'s return curves).

    python benchmarks/ml10_quick.py [--steps 120000] [--seeds 3] [--jobs 2]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from taskrl.report import write_report
from taskrl.run import read_metrics

sys.path.insert(0, str(Path(__file__).parent))
from _results import RESULTS_DIR as RESULTS
from _results import write_results
from _runs import needs_steps, resume_command, run_queue, train_command

PRESETS = ("ml10-demo-quick", "ml10-rewards-quick")


def _jsonl(path: Path) -> list[dict]:
    return [json.loads(x) for x in path.read_text().splitlines() if x.strip()]


def _curve(evals: list[list[dict]], key: str) -> tuple[list[int], list[float], list[float]]:
    """Mean ± std over runs of ``key`` at the eval steps all runs share."""
    steps = sorted(set.intersection(*({e["env_steps"] for e in ev} for ev in evals)))
    ys = np.array([[next(e[key] for e in ev if e["env_steps"] == s) for s in steps]
                   for ev in evals])
    return steps, ys.mean(axis=0).tolist(), ys.std(axis=0).tolist()


def _train_trial_success(run_dir: Path, end: int) -> float:
    """Average training trial success over the episodes of the last quarter of training
    (up to env step ``end``)."""
    rows = [r for r in read_metrics(run_dir)
            if "trial_success" in r and r["env_steps"] <= end]
    tail = rows[len(rows) * 3 // 4:]
    n = sum(r["episodes"] for r in tail)
    return float(sum(r["trial_success"] * r["episodes"] for r in tail) / n) if n else float("nan")


def summarize_preset(run_dirs: list[Path], steps: int) -> dict:
    """Curves and final metrics over the evaluations up to the first one at or past ``steps``
    (a run trained further, e.g. by an earlier ``--extend``, is cut there)."""
    evals = []
    for d in run_dirs:
        ev = _jsonl(d / "eval" / "evals.jsonl")
        end = next((e["env_steps"] for e in ev if e["env_steps"] >= steps), ev[-1]["env_steps"])
        evals.append([e for e in ev if e["env_steps"] <= end])
    out: dict = {"seeds": len(run_dirs)}
    for split in ("train", "test"):
        steps, mean, std = _curve(evals, f"{split}/success")
        out[f"{split}_success_curve"] = {"env_steps": steps, "mean": mean, "std": std}
        last = [ev[-1] for ev in evals]
        n_trials = sum(1 for k in last[0] if k.startswith(f"{split}/success/trial_"))
        out[f"{split}_final"] = {
            "success_mean": float(np.mean([e[f"{split}/success"] for e in last])),
            "success_std": float(np.std([e[f"{split}/success"] for e in last])),
            "success_per_trial": [float(np.mean([e[f"{split}/success/trial_{i}"] for e in last]))
                                  for i in range(n_trials)],
            "steps_to_success_per_trial": [
                float(np.mean([e[f"{split}/steps_to_success/trial_{i}"] for e in last]))
                for i in range(n_trials)],
            "success_per_task": {
                k.split("/", 2)[2]: float(np.mean([e[k] for e in last]))
                for k in last[0]
                if k.startswith(f"{split}/success/") and "trial_" not in k},
            "best_success_mean": float(max(mean)),
        }
    out["train_episodes_trial_success_last_quarter"] = [
        _train_trial_success(d, ev[-1]["env_steps"]) for d, ev in zip(run_dirs, evals, strict=True)]
    out["env_steps"] = int(evals[0][-1]["env_steps"])
    return out


def plot(res: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 4), sharey=True)
    for ax, split in zip(axes, ("train", "test"), strict=True):
        for preset, r in res["presets"].items():
            c = r[f"{split}_success_curve"]
            x, m, s = np.array(c["env_steps"]), np.array(c["mean"]), np.array(c["std"])
            ax.plot(x, m, label=f"{preset} (n={r['seeds']})")
            ax.fill_between(x, m - s, m + s, alpha=0.2)
        ax.set_title(f"ML10 {split} tasks")
        ax.set_xlabel("environment steps")
        ax.set_ylim(-0.02, 1.02)
        ax.legend()
    axes[0].set_ylabel("average trial success (stochastic policy)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--steps", type=int, default=120_000)
    p.add_argument("--evals", type=int, default=4, help="evaluations after the one at step 0")
    p.add_argument("--seeds", type=int, default=3)
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("--root", default="runs/bench-ml10_quick")
    p.add_argument("--name", default="ml10_quick", help="name of the result files")
    p.add_argument("--extend", action="store_true",
                   help=("resume finished runs with fewer steps up to --steps (keep --evals so "
                         "eval_every stays the same)"))
    p.add_argument("--override", action="append", default=[],
                   help="extra key=value config override (e.g. for a smoke test)")
    args = p.parse_args()
    root = Path(args.root)
    every = args.steps // args.evals
    overrides = [f"total_steps={args.steps}", f"eval_every={every}",
                 f"checkpoint_every={every}", *args.override]
    t0 = time.time()
    todo = [train_command(preset, s, overrides, root / preset / f"seed{s}")
            for s in range(args.seeds) for preset in PRESETS
            if not (root / preset / f"seed{s}" / "checkpoints").exists()]
    if args.extend:  # finished shorter runs: resume them with the larger budget (exact)
        todo += [resume_command(d, args.steps) for s in range(args.seeds) for preset in PRESETS
                 if needs_steps(d := root / preset / f"seed{s}", args.steps)]
    run_queue(todo, args.jobs)
    res: dict = {
        "benchmark": "ML10 (Meta-World v3 reward functions), 3 trials per episode",
        "seeds": args.seeds, "env_steps": args.steps, "thesis_env_steps": 400_000_000,
        "runs_trained_by_this_invocation": len(todo),
        "wall_clock_s_of_this_invocation": round(time.time() - t0, 1),
        "date": time.strftime("%Y-%m-%d"),
        "command": (f"python benchmarks/ml10_quick.py --steps {args.steps} --evals {args.evals} "
                    f"--seeds {args.seeds} --jobs {args.jobs}"
                    + ("" if not args.extend else " --extend")
                    + "".join(f" --override {o}" for o in args.override)
                    + ("" if args.name == "ml10_quick" else f" --name {args.name}")),
        "evaluation": ("10 episodes per split per evaluation (train: 1 per class; test: 2 per "
                       "class), stochastic policy, fixed goals"),
        "presets": {},
    }
    for preset in PRESETS:
        dirs = [root / preset / f"seed{s}" for s in range(args.seeds)]
        res["presets"][preset] = summarize_preset(dirs, args.steps)
    lines = [f"`{res['command']}` ({res['date']}); thesis budget 4e8 env steps.", "",
             ("| preset | seeds | env steps | train success (final, mean ± std) | test success "
              "(final) | best mean train / test | train success per trial | test success per "
              "trial | test steps to success per trial | training-episode trial success "
              "(last quarter, per seed) |"),
             "|---|---|---|---|---|---|---|---|---|---|"]
    for preset, r in res["presets"].items():
        tr, te = r["train_final"], r["test_final"]

        def fmt(xs: list[float], digits: int = 2) -> str:
            return " / ".join(f"{x:.{digits}f}" for x in xs)

        lines.append(
            f"| {preset} | {r['seeds']} | {r['env_steps']} | {tr['success_mean']:.3f} ± "
            f"{tr['success_std']:.3f} | {te['success_mean']:.3f} ± {te['success_std']:.3f} | "
            f"{tr['best_success_mean']:.3f} / {te['best_success_mean']:.3f} | "
            f"{fmt(tr['success_per_trial'])} | {fmt(te['success_per_trial'])} | "
            f"{fmt(te['steps_to_success_per_trial'], 0)} | "
            f"{fmt(r['train_episodes_trial_success_last_quarter'], 3)} |")
    lines += ["", "Per-task final success (mean over seeds):", ""]
    for preset, r in res["presets"].items():
        tasks = {**r["train_final"]["success_per_task"], **r["test_final"]["success_per_task"]}
        lines.append(f"- {preset}: " + ", ".join(f"{k} {v:.2f}" for k, v in tasks.items()))
    write_results(args.name, res, lines)
    plot(res, RESULTS / f"{args.name}.png")
    write_report([root], RESULTS / args.name)
    print("\n".join(lines))


if __name__ == "__main__":
    main()
