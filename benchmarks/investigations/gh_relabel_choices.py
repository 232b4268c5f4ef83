"""Which tasks does each relabeler give a trajectory? Read from the replay buffers of finished
Generalized Hindsight runs (thesis 001 Algorithm 3, lines 6-9: each trajectory stored under its
own z and then under each relabeled z').

The question (issue 32, Fig 3.4d): on HalfCheetahMultiObjective AIR ends *below* None while
advantage relabeling ends above it. For every run under ``--root`` (``ROOT/<family>/<strategy>/
seedK``, as ``benchmarks/gh_mujoco.py`` lays them out) this reads ``buffer/tasks`` of the newest
checkpoint. With one relabeled copy per trajectory and no eviction (gh_mujoco's replay holds the
whole budget) the buffer is blocks of one trajectory each, the original first and its relabeled
copy next, so the pair (z, z') is the first task of blocks 2k and 2k + 1; the script checks that
every block holds one task and stops with a one-line error otherwise. Per run:

- ``cos_own_relabeled_mean`` / ``_median``, ``share_cos_above_0_9``: z · z' (HalfCheetah's z is a
  unit vector), how close the chosen task is to the trajectory's own; beside it
  ``cos_random_pair_mean``, the same for z and the z' of another trajectory (no relation);
- ``relabeled_abs_mean`` / ``original_abs_mean``: the mean |z'_i| and |z_i| per component
  (HalfCheetah: forward velocity, control, height, angular velocity), and
  ``relabeled_largest_share``: how often each component is the largest in |z'|: where in task
  space the relabeled copies go compared with the tasks the agent was given;
- for AIR, ``air_chosen_percentile_second_half_mean``: the chosen candidate's percentile among
  the cached trajectories (the logged ``relabel/air_chosen_percentile``), over the second half.

Writes ``benchmarks/results/<--name>.{json,md}``.

    python benchmarks/investigations/gh_relabel_choices.py --root /work/runs/gh_hc450k \\
        --family HalfCheetahMultiObjective --strategies advantage,air --name gh_relabel_choices_hc
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from _results import RESULTS_DIR, md_table, write_results

from taskrl.checkpoint import list_checkpoints
from taskrl.run import read_metrics


def pairs_of(tasks: np.ndarray, block: int) -> tuple[np.ndarray, np.ndarray]:
    """(own z, relabeled z') per trajectory from a buffer of ``block``-long trajectory copies,
    the original first (module docstring)."""
    n = len(tasks) // block
    if n < 2 or len(tasks) != n * block:
        raise SystemExit(f"gh_relabel_choices: {len(tasks)} stored steps are not whole blocks of "
                         f"{block}; this reads runs whose episodes all last {block} steps")
    blocks = tasks.reshape(n, block, -1)
    if not np.allclose(blocks, blocks[:, :1]):
        raise SystemExit("gh_relabel_choices: a block of the buffer holds more than one task; "
                         "the runs must store one relabeled copy per fixed-length trajectory")
    first = blocks[:, 0]
    m = n // 2
    return first[0:2 * m:2], first[1:2 * m:2]


def choices(own: np.ndarray, relabeled: np.ndarray, rng: np.random.Generator) -> dict:
    """The per-run numbers of the module docstring."""
    cos = np.sum(own * relabeled, axis=1)
    other = relabeled[rng.permutation(len(relabeled))]
    largest = np.bincount(np.abs(relabeled).argmax(1), minlength=own.shape[1]) / len(relabeled)
    return {"pairs": len(own),
            "cos_own_relabeled_mean": float(cos.mean()),
            "cos_own_relabeled_median": float(np.median(cos)),
            "share_cos_above_0_9": float(np.mean(cos > 0.9)),
            "cos_random_pair_mean": float(np.sum(own * other, axis=1).mean()),
            "relabeled_abs_mean": np.abs(relabeled).mean(0).tolist(),
            "original_abs_mean": np.abs(own).mean(0).tolist(),
            "relabeled_largest_share": largest.tolist()}


def run_choices(run_dir: Path, horizon: int, rng: np.random.Generator) -> dict:
    ckpts = list_checkpoints(run_dir / "checkpoints")
    if not ckpts:
        raise SystemExit(f"gh_relabel_choices: {run_dir} has no checkpoint to read")
    with np.load(ckpts[-1]) as f:
        tasks = f["buffer/tasks"]
    out = {"checkpoint": ckpts[-1].name, **choices(*pairs_of(tasks, horizon), rng)}
    pct = [r["relabel/air_chosen_percentile"] for r in read_metrics(run_dir)
           if "relabel/air_chosen_percentile" in r]
    if pct:  # AIR: the chosen candidate's percentile in the cache, second half of the run
        out["air_chosen_percentile_second_half_mean"] = float(np.mean(pct[len(pct) // 2:]))
    return out


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--root", required=True)
    p.add_argument("--family", default="HalfCheetahMultiObjective")
    p.add_argument("--strategies", default="advantage,air")
    p.add_argument("--horizon", type=int, default=1000, help="every episode's length")
    p.add_argument("--name", default="gh_relabel_choices")
    args = p.parse_args(argv)
    rng = np.random.default_rng(0)
    out: dict = {"root": args.root, "family": args.family, "strategies": {}}
    rows = []
    for s in args.strategies.split(","):
        dirs = sorted((Path(args.root) / args.family / s).glob("seed*"))
        if not dirs:
            raise SystemExit(f"gh_relabel_choices: no runs under {args.root}/{args.family}/{s}")
        runs = {d.name: run_choices(d, args.horizon, rng) for d in dirs}
        mean = {k: float(np.mean([r[k] for r in runs.values()]))
                for k in ("cos_own_relabeled_mean", "share_cos_above_0_9", "cos_random_pair_mean")}
        for k in ("relabeled_abs_mean", "original_abs_mean", "relabeled_largest_share"):
            mean[k] = np.mean([r[k] for r in runs.values()], 0).tolist()
        pct = [r["air_chosen_percentile_second_half_mean"] for r in runs.values()
               if "air_chosen_percentile_second_half_mean" in r]
        if pct:
            mean["air_chosen_percentile_second_half_mean"] = float(np.mean(pct))
        out["strategies"][s] = {"runs": runs, "mean_over_runs": mean}
        rows.append((s, len(runs), f"{mean['cos_own_relabeled_mean']:.2f}",
                     f"{mean['share_cos_above_0_9']:.2f}", f"{mean['cos_random_pair_mean']:.2f}",
                     " / ".join(f"{x:.2f}" for x in mean["relabeled_abs_mean"]),
                     " / ".join(f"{x:.2f}" for x in mean["original_abs_mean"]),
                     " / ".join(f"{x:.2f}" for x in mean["relabeled_largest_share"])))
    table = md_table(("strategy", "runs", "z·z' mean", "share z·z' > 0.9", "z·z' of unrelated pairs",
                      "mean abs z' per component", "mean abs z per component",
                      "share of z' led by each component"), rows)
    write_results(args.name, out, f"{args.family}, runs under `{args.root}`.\n\n{table}\n",
                  out_dir=RESULTS_DIR)
    print(table)


if __name__ == "__main__":
    main()
