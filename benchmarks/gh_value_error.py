"""The critic's error on the tasks advantage relabeling picks, over the seeds of the Fig 3.4
groups (issue 15 item 4: why advantage relabeling degrades on PointReacher).

For every seed dir of each ``--groups`` group under ``ROOT/ENV/`` (the layout
``benchmarks/gh_point.py`` writes), :func:`taskrl.analysis.value_error.value_error_of_run` on
its newest checkpoint: the run's stochastic policy on ``--tasks`` random tasks, each trajectory
relabeled by advantage and random from the same K = 100 candidates, and the critic's
V(s0, z) on the chosen tasks against Monte-Carlo soft values of ``--rollouts`` rollouts. Per
group: each seed's row and the mean ± std over seeds of the bias V̂ − V_MC per strategy (a
bias below random's is the winner's curse: advantage's argmax of R − V̂ favours tasks whose
value the critic underestimates) and the share of advantage's estimated advantage that is
critic error. Writes ``benchmarks/results/gh_value_error.{json,md}``.

    python benchmarks/gh_value_error.py --root runs/bench-gh_point --env PointReacher \
        --groups none,advantage          # about 30 s per seed on 2 cores

A group named in ``--groups`` with no seed dir here keeps its entry of the results file (same
env, tasks and rollouts), marked ``kept_from``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from taskrl.analysis.value_error import DEFAULT_STRATEGIES, OWN, value_error_of_run

sys.path.insert(0, str(Path(__file__).parent))
from _results import Recorder, marked_kept, md_table, previous_results


def seed_dirs(group_dir: Path) -> list[Path]:
    """The group's seed dirs that hold a checkpoint, in seed order."""
    dirs = [d for d in group_dir.glob("seed*") if any((d / "checkpoints").glob("ckpt_*.npz"))]
    return sorted(dirs, key=lambda d: int(d.name[4:]))


def summarise(rows: list[dict]) -> dict:
    """Mean ± std over seeds of each strategy's bias, and of the share of advantage's
    estimated advantage that is critic error ((Â − A_MC) / Â)."""
    out: dict = {}
    for name in (*DEFAULT_STRATEGIES, OWN):
        bias = [r["strategies"][name]["bias_mean"] for r in rows]
        out[name] = {"bias_mean": float(np.mean(bias)), "bias_std": float(np.std(bias, ddof=1))
                     if len(bias) > 1 else 0.0}
    adv = [r["strategies"]["advantage"] for r in rows]
    share = [(a["advantage_hat_mean"] - a["advantage_mc_mean"]) / a["advantage_hat_mean"]
             for a in adv if a["advantage_hat_mean"] > 0]
    out["advantage_error_share"] = float(np.mean(share)) if share else None
    return out


def kept_groups(previous: dict | None, env: str, tasks: int, rollouts: int) -> dict:
    """Groups of the previous results file that may stand in for groups with no seed dir on
    this machine (run dirs are not in git): only from a file of the same env, task and rollout
    counts; each marked ``kept_from`` with that file's date."""
    if not previous or (previous.get("env"), previous.get("tasks"),
                        previous.get("rollouts")) != (env, tasks, rollouts):
        return {}
    return marked_kept(previous.get("groups") or {}, (previous.get("meta") or {}).get("date"))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--root", default="runs/bench-gh_point")
    p.add_argument("--env", default="PointReacher")
    p.add_argument("--groups", default="none,advantage")
    p.add_argument("--tasks", type=int, default=200)
    p.add_argument("--rollouts", type=int, default=16)
    args = p.parse_args()
    rec = Recorder("gh_value_error")
    kept = kept_groups(previous_results("gh_value_error"), args.env, args.tasks, args.rollouts)
    groups: dict = {}
    for group in [g for g in args.groups.split(",") if g]:
        dirs = seed_dirs(Path(args.root) / args.env / group)
        if not dirs and group in kept:
            print(f"{group}: no seed dir here; kept from the results file of "
                  f"{kept[group]['kept_from']}")
            groups[group] = kept[group]
            continue
        if not dirs:
            print(f"{group}: no seed dir with a checkpoint under {args.root}/{args.env}/{group}")
            continue
        rows = []
        for d in dirs:
            res = value_error_of_run(d, n_tasks=args.tasks, n_rollouts=args.rollouts)
            rows.append({"seed_dir": d.name, "env_steps": res["env_steps"], "soft": res["soft"],
                         "strategies": res["strategies"]})
            print(f"{group}/{d.name} at {res['env_steps']}: " + ", ".join(
                f"{k} bias {v['bias_mean']:+.3f}" for k, v in res["strategies"].items()))
        groups[group] = {"seeds": rows, "summary": summarise(rows)}
    table = []
    for group, g in groups.items():
        s = g["summary"]
        steps = sorted({r["env_steps"] for r in g["seeds"]})
        share = s["advantage_error_share"]
        mark = " *" if g.get("kept_from") else ""
        table.append([group + mark, len(g["seeds"]), "/".join(map(str, steps)),
                      *(f"{s[n]['bias_mean']:+.3f} ± {s[n]['bias_std']:.3f}"
                        for n in (*DEFAULT_STRATEGIES, OWN)),
                      "—" if share is None else f"{share:.2f}"])
    body = [
        (f"`{args.env}` groups under `{args.root}`: per seed, the newest checkpoint's stochastic "
         f"policy on {args.tasks} random tasks; advantage and random each pick one of the same "
         f"K = 100 candidates; bias = V̂(s0, z) − V_MC(s0, z) with V_MC the soft value of "
         f"{args.rollouts} rollouts (first action π_det; SAC's entropy bonus included). Mean ± "
         "std over seeds. Share: (Â − A_MC) / Â of advantage's chosen tasks, the part of the "
         "advantage it selects on that is critic error." + "".join(
             f" Group {name} (*) kept from the results file of {g['kept_from']} (no run dir "
             "on this machine)." for name, g in groups.items() if g.get("kept_from"))), "",
        md_table(["run group", "seeds", "env steps", "bias: advantage's pick", "bias: random",
                  "bias: own z", "share of Â that is error"], table),
    ]
    rec.write({"env": args.env, "root": str(args.root), "tasks": args.tasks,
               "rollouts": args.rollouts, "groups": groups}, body)
    print("\n".join(body))


if __name__ == "__main__":
    main()
