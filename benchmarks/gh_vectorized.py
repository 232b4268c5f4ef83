"""Seeds vectorised in one program vs sequential runs (issue 15 item 1), and bf16 vs f32.

1. ``vectorized_speedup``: N seeds (default 5) of ``gh-pointreacher-air`` trained by
   :func:`taskrl.trainers.hindsight_vectorized.run_vectorized` vs the same N seeds as N
   sequential ``Run.train`` calls, side by side in one process (same machine, same load):
   wall-clock of the N sequential runs / wall-clock of the vectorised group, each including
   its own JIT compile and the step-0 and final evaluations on the preset's 500 eval tasks.
   Also the steady-state ratio of the train loops (the ``time/*`` metrics after the first
   update loop) and that the per-seed final returns agree.
   The budget is shortened (``--total-steps``, ``--warmup-steps``) so the whole benchmark
   takes at most about 15 minutes on 2 CPU cores; the network, batch, updates per loop and
   replay are the preset's (the original settings: 3x300 SAC, 100 updates per 20 steps).
2. ``bf16``: one loop's 100 updates of the preset's SAC for N seeds in one vmapped call with
   ``bf16_matmul`` off and on (same states, same batches): time and the relative difference
   of the resulting Q-values and losses.

    python benchmarks/gh_vectorized.py            # about 10-15 minutes on 2 cores
    python benchmarks/gh_vectorized.py --quick    # tiny nets and budget: checks it runs
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from _results import Recorder, md_table

from taskrl.config import GHConfig, apply_overrides
from taskrl.presets import get_preset
from taskrl.run import Run, read_metrics
from taskrl.trainers.hindsight_vectorized import run_vectorized

PRESET = "gh-pointreacher-air"
QUICK = ["hidden=32,32", "updates_per_loop=5", "cache_size=20", "eval_tasks=50"]


def steady_loop_s(run_dir: Path) -> float:
    """Median collect + relabel + update seconds of the loops with updates (the first one,
    which compiles, left out)."""
    rows = [r for r in read_metrics(run_dir) if "q_loss" in r][1:]
    return float(np.median([r["time/collect_s"] + r["time/relabel_s"] + r["time/update_s"]
                            for r in rows])) if rows else float("nan")


def final_return(run_dir: Path) -> float:
    return float([r for r in read_metrics(run_dir) if "eval_return" in r][-1]["eval_return"])


def speedup(config: GHConfig, seeds: list[int], root: Path) -> dict:
    t0 = time.perf_counter()
    vec_dirs = run_vectorized(config, seeds, root / "vectorized")
    vec_s = time.perf_counter() - t0
    seq_s, seq_dirs = 0.0, []
    for s in seeds:
        t0 = time.perf_counter()
        run = Run.create(replace(config, seed=s), root / "sequential" / f"seed{s}")
        run.train(progress=False)
        seq_s += time.perf_counter() - t0
        seq_dirs.append(run.run_dir)
    # The group's loop: collect and update are shared by its seeds, relabeling is per seed
    # (as in a sequential seed's loop), so a group loop is collect + update + every relabel.
    vec_rows = [[r for r in read_metrics(d) if "q_loss" in r][1:] for d in vec_dirs]
    vec_loop = float(np.median([
        row["time/collect_s"] + row["time/update_s"] + sum(rs[k]["time/relabel_s"]
                                                          for rs in vec_rows)
        for k, row in enumerate(vec_rows[0])])) if vec_rows[0] else float("nan")
    seq_loop = float(sum(steady_loop_s(d) for d in seq_dirs))
    fin_vec = [final_return(d) for d in vec_dirs]
    fin_seq = [final_return(d) for d in seq_dirs]
    return {
        "vectorized_speedup": round(seq_s / vec_s, 3),
        "steady_state_loop_speedup": round(seq_loop / vec_loop, 3),
        "vectorized_wall_s": round(vec_s, 1), "sequential_wall_s": round(seq_s, 1),
        "vectorized_loop_s": round(vec_loop, 3), "sequential_loop_s_sum": round(seq_loop, 3),
        "final_eval_return_vectorized": fin_vec, "final_eval_return_sequential": fin_seq,
        "final_eval_return_max_abs_diff": float(np.max(np.abs(np.subtract(fin_vec, fin_seq)))),
    }


def bf16_check(config: GHConfig, n_seeds: int, repeats: int) -> dict:
    """One loop's updates for ``n_seeds`` in one vmapped call, f32 vs bf16 layers."""
    import jax

    from taskrl.agents.offpolicy import make_offpolicy_agent
    from taskrl.trainers.hindsight_vectorized import _stack

    rng = np.random.default_rng(0)
    u, b = config.updates_per_loop, config.batch_size
    batches = {"obs": rng.uniform(-1, 1, (n_seeds, u, b, 5)).astype(np.float32),
               "actions": rng.uniform(-1, 1, (n_seeds, u, b, 2)).astype(np.float32),
               "rewards": rng.normal(-1, 0.5, (n_seeds, u, b)).astype(np.float32),
               "next_obs": rng.uniform(-1, 1, (n_seeds, u, b, 5)).astype(np.float32),
               "terminated": np.zeros((n_seeds, u, b), np.float32),
               "tasks": rng.uniform(0, 1, (n_seeds, u, b, 6)).astype(np.float32)}
    mask = np.ones(n_seeds, bool)
    out = {}
    for bf16 in (False, True):
        cfg = replace(config, bf16_matmul=bf16)
        agents = [make_offpolicy_agent("sac", 5, 2, 6, cfg, s) for s in range(n_seeds)]
        update, _ = agents[0].group_functions()
        states = _stack([a.state for a in agents])
        new, metrics = update(states, batches, mask)  # compile
        jax.block_until_ready(new)
        times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            new, metrics = update(states, batches, mask)
            jax.block_until_ready(new)
            times.append(time.perf_counter() - t0)
        q = np.asarray(jax.vmap(agents[0].q.apply)(
            new.critic, batches["obs"][:, 0], batches["tasks"][:, 0], batches["actions"][:, 0]))
        out["bf16" if bf16 else "f32"] = {
            "update_call_s": float(np.median(times)), "q": q,
            "metrics": {k: np.asarray(v).tolist() for k, v in metrics.items()}}
    f32, bf = out["f32"], out["bf16"]
    rel_q = float(np.max(np.abs(bf["q"] - f32["q"])) / np.max(np.abs(f32["q"])))
    return {
        "seeds": n_seeds, "updates_per_call": u, "batch_size": b, "hidden": list(config.hidden),
        "f32_update_call_s": round(f32["update_call_s"], 3),
        "bf16_update_call_s": round(bf["update_call_s"], 3),
        "bf16_speedup": round(f32["update_call_s"] / bf["update_call_s"], 3),
        "q_max_rel_diff_after_one_loop": rel_q,
        "q_loss_f32": f32["metrics"]["q_loss"], "q_loss_bf16": bf["metrics"]["q_loss"],
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--seeds", type=int, default=5)
    p.add_argument("--total-steps", type=int, default=600)
    p.add_argument("--warmup-steps", type=int, default=200)
    p.add_argument("--bf16-repeats", type=int, default=3)
    p.add_argument("--quick", action="store_true")
    p.add_argument("--keep", action="store_true", help="keep the run dirs (default: deleted)")
    args = p.parse_args()
    rec = Recorder("gh_vectorized_quick" if args.quick else "gh_vectorized")
    overrides = [f"total_steps={args.total_steps}", f"warmup_steps={args.warmup_steps}",
                 f"eval_every={args.total_steps}", f"checkpoint_every={args.total_steps}"]
    if args.quick:
        overrides = ["total_steps=120", "warmup_steps=40", "eval_every=120",
                     "checkpoint_every=120", *QUICK]
    config = apply_overrides(get_preset(PRESET), overrides)
    seeds = list(range(args.seeds))
    root = Path(tempfile.mkdtemp(prefix="gh_vectorized-"))
    try:
        res = {"preset": PRESET, "overrides": overrides, "seeds": seeds, "quick": args.quick}
        res.update(speedup(config, seeds, root))
        res["bf16"] = bf16_check(config, len(seeds), 1 if args.quick else args.bf16_repeats)
    finally:
        if not args.keep:
            shutil.rmtree(root, ignore_errors=True)
    bf = res["bf16"]
    body = [
        (f"{len(seeds)} seeds of `{PRESET}` ({' '.join(overrides)}), vectorised in one "
         f"program vs {len(seeds)} sequential runs, side by side in one process."), "",
        md_table(["measure", "value"], [
            ["vectorized_speedup (sequential wall / vectorised wall, compile included)",
             res["vectorized_speedup"]],
            ["steady-state train-loop speedup", res["steady_state_loop_speedup"]],
            ["vectorised wall s", res["vectorized_wall_s"]],
            ["sequential wall s", res["sequential_wall_s"]],
            ["max |final eval return vectorised − sequential|",
             f"{res['final_eval_return_max_abs_diff']:.2e}"],
            ["bf16 / f32 update call s", f"{bf['bf16_update_call_s']} / {bf['f32_update_call_s']}"],
            ["bf16 speedup of the vmapped update", bf["bf16_speedup"]],
            ["max rel. Q difference after one loop (bf16 vs f32)",
             f"{bf['q_max_rel_diff_after_one_loop']:.2e}"],
        ]),
    ]
    rec.write(res, body)
    print("\n".join(body))


if __name__ == "__main__":
    main()
