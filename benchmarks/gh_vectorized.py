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
   Both paths are compiled by an untimed one-loop warm-up run first (a long run pays the
   compile once), and the timed training is interleaved in ``--segments`` pieces (the group
   resumed to the next step, then each sequential run), so a change of the machine's load
   hits both paths alike. The warm-up group also times the seed axes (``seed_axis="auto"``,
   once per group like the compile: ``2 (1 + TUNE_ROUNDS)`` group updates); the timed group
   uses the axis it chose, and the JSON gives the choice and its timings.
   The final returns of the two paths agree exactly on ``lax.map``; on ``jax.vmap`` the
   batched matrix products round differently, and over a few thousand updates at lr 3e-3 the
   runs drift apart (tests/trainers check both axes against single runs on short runs).
2. ``updates``: ``--updates`` updates of the preset's SAC for N seeds: N sequential calls vs one
   call with the seeds on ``lax.map`` / ``jax.vmap``, with ``bf16_matmul`` off and on (same
   states, same batches): time, and the relative difference of the resulting Q-values.

    python benchmarks/gh_vectorized.py            # about 10-15 minutes on 2 cores
    python benchmarks/gh_vectorized.py --quick    # tiny nets and budget: checks it runs
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import yaml

sys.path.insert(0, str(Path(__file__).parent))
from _results import Recorder, md_table

from taskrl.config import GHConfig, apply_overrides
from taskrl.presets import get_preset
from taskrl.run import Run, read_metrics
from taskrl.trainers.hindsight_vectorized import AXIS_FILE, resume_vectorized, run_vectorized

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


def _set_total_steps(run_dir: Path, config: GHConfig) -> None:
    (run_dir / "config.yaml").write_text(yaml.safe_dump(config.to_dict(), sort_keys=False))


def speedup(config: GHConfig, seeds: list[int], root: Path, segments: int) -> dict:
    """Both paths trained to the same steps in ``segments`` interleaved pieces after the
    warm-up steps (each piece: the group resumed to the next step, then each sequential run
    resumed to it), so a change of the machine's background load hits both alike."""
    # Warm-up, untimed: one update loop of each path compiles every function at these shapes
    # (what a long run pays once), so the timed runs compare the training itself.
    short = replace(config, total_steps=config.warmup_steps + config.steps_per_loop)
    t0 = time.perf_counter()
    warm_dirs = run_vectorized(short, seeds, root / "warmup-vectorized")
    warm_vec = time.perf_counter() - t0
    tuned = json.loads((warm_dirs[0] / AXIS_FILE).read_text())
    t0 = time.perf_counter()
    Run.create(replace(short, seed=seeds[0]), root / "warmup-single").train(progress=False)
    warm_single = time.perf_counter() - t0
    spl = config.steps_per_loop
    grid = np.linspace(config.warmup_steps, config.total_steps, segments + 1)
    ends = sorted({int(np.ceil(x / spl) * spl) for x in grid} | {config.total_steps})
    vec_dirs = [root / "vectorized" / f"seed{s}" for s in seeds]
    seq_dirs = [root / "sequential" / f"seed{s}" for s in seeds]
    vec_s, seq_s, pieces = 0.0, 0.0, []
    for k, end in enumerate(ends):
        cfg = replace(config, total_steps=end)
        t0 = time.perf_counter()
        if k == 0:
            run_vectorized(cfg, seeds, root / "vectorized", seed_axis=tuned["seed_axis"])
        else:
            for s, d in zip(seeds, vec_dirs, strict=True):
                _set_total_steps(d, replace(cfg, seed=s))
            resume_vectorized(vec_dirs)
        v = time.perf_counter() - t0
        t0 = time.perf_counter()
        for s, d in zip(seeds, seq_dirs, strict=True):
            if k == 0:
                Run.create(replace(cfg, seed=s), d).train(progress=False)
            else:
                _set_total_steps(d, replace(cfg, seed=s))
                Run.resume(d).train(progress=False)
        q = time.perf_counter() - t0
        vec_s, seq_s = vec_s + v, seq_s + q
        pieces.append({"to_env_step": end, "vectorized_s": round(v, 1),
                       "sequential_s": round(q, 1), "load": [round(x, 2) for x in os.getloadavg()]})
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
        "pieces": pieces,
        "warmup_wall_s": {"vectorized": round(warm_vec, 1), "single": round(warm_single, 1)},
        "seed_axis": tuned["seed_axis"], "seed_axis_timed_s": tuned["timed_s"],
        "vectorized_loop_s": round(vec_loop, 3), "sequential_loop_s_sum": round(seq_loop, 3),
        "final_eval_return_vectorized": fin_vec, "final_eval_return_sequential": fin_seq,
        "final_eval_return_max_abs_diff": float(np.max(np.abs(np.subtract(fin_vec, fin_seq)))),
    }


def update_check(config: GHConfig, n_seeds: int, updates: int, repeats: int) -> dict:
    """``updates`` updates of the preset's SAC for ``n_seeds`` seeds: sequential single-seed
    calls vs one call with the seeds on ``lax.map`` / ``jax.vmap``, float32 and bf16 layers
    (same states, same batches; medians of ``repeats`` interleaved calls)."""
    import jax

    from taskrl.agents.offpolicy import make_offpolicy_agent
    from taskrl.trainers.hindsight_vectorized import _stack

    rng = np.random.default_rng(0)
    u, b = updates, config.batch_size
    batches = {"obs": rng.uniform(-1, 1, (n_seeds, u, b, 5)).astype(np.float32),
               "actions": rng.uniform(-1, 1, (n_seeds, u, b, 2)).astype(np.float32),
               "rewards": rng.normal(-1, 0.5, (n_seeds, u, b)).astype(np.float32),
               "next_obs": rng.uniform(-1, 1, (n_seeds, u, b, 5)).astype(np.float32),
               "terminated": np.zeros((n_seeds, u, b), np.float32),
               "tasks": rng.uniform(0, 1, (n_seeds, u, b, 6)).astype(np.float32)}
    per_seed = [{k: v[i] for k, v in batches.items()} for i in range(n_seeds)]
    mask = np.ones(n_seeds, bool)
    calls, q_values = {}, {}
    for bf16 in (False, True):
        cfg = replace(config, bf16_matmul=bf16)
        agents = [make_offpolicy_agent("sac", 5, 2, 6, cfg, s) for s in range(n_seeds)]
        states = _stack([a.state for a in agents])
        tag = "bf16" if bf16 else "f32"
        single = agents[0]._update_many

        def sequential(agents=agents, single=single):
            return [single(a.state, bt)[0] for a, bt in zip(agents, per_seed, strict=True)]

        calls[f"sequential_{tag}"] = sequential
        for axis in ("map", "vmap"):
            update, _ = agents[0].group_functions(axis)
            calls[f"{axis}_{tag}"] = (lambda update=update, states=states:
                                      update(states, batches, mask)[0])
        new = calls[f"map_{tag}"]()
        q_values[tag] = np.asarray(jax.vmap(agents[0].q.apply)(
            new.critic, batches["obs"][:, 0], batches["tasks"][:, 0], batches["actions"][:, 0]))
    for fn in calls.values():  # compile
        jax.block_until_ready(fn())
    times: dict[str, list[float]] = {k: [] for k in calls}
    for _ in range(repeats):
        for name, fn in calls.items():
            t0 = time.perf_counter()
            jax.block_until_ready(fn())
            times[name].append(time.perf_counter() - t0)
    med = {k: float(np.median(v)) for k, v in times.items()}
    rel_q = float(np.max(np.abs(q_values["bf16"] - q_values["f32"]))
                  / np.max(np.abs(q_values["f32"])))
    return {
        "seeds": n_seeds, "updates_per_call": u, "batch_size": b, "hidden": list(config.hidden),
        "call_s": {k: round(v, 4) for k, v in med.items()},
        "map_vs_sequential_f32": round(med["sequential_f32"] / med["map_f32"], 3),
        "vmap_vs_sequential_f32": round(med["sequential_f32"] / med["vmap_f32"], 3),
        "bf16_speedup_map": round(med["map_f32"] / med["map_bf16"], 3),
        "bf16_speedup_sequential": round(med["sequential_f32"] / med["sequential_bf16"], 3),
        "q_max_rel_diff_bf16_vs_f32": rel_q,
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--seeds", type=int, default=5)
    p.add_argument("--total-steps", type=int, default=600)
    p.add_argument("--warmup-steps", type=int, default=200)
    p.add_argument("--updates", type=int, default=20,
                   help="updates per call in the update timing (part 2)")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--segments", type=int, default=4,
                   help="interleaved pieces of the timed training after the warm-up steps")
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
        res.update(speedup(config, seeds, root, 1 if args.quick else args.segments))
        res["updates"] = update_check(config, len(seeds), 2 if args.quick else args.updates,
                                      1 if args.quick else args.repeats)
    finally:
        if not args.keep:
            shutil.rmtree(root, ignore_errors=True)
    up = res["updates"]
    body = [
        (f"{len(seeds)} seeds of `{PRESET}` ({' '.join(overrides)}), vectorised in one "
         f"program vs {len(seeds)} sequential runs, side by side in one process (both paths "
         "compiled by an untimed warm-up run first; the timed training interleaved in "
         f"{len(res['pieces'])} pieces). Seed axis: `{res['seed_axis']}`, chosen by the "
         "warm-up group's timing of one group update on each axis ("
         + ", ".join(f"{k} {v:.3f} s" for k, v in res["seed_axis_timed_s"].items()) + ")."),
        "",
        md_table(["measure", "value"], [
            ["vectorized_speedup (sequential wall / vectorised wall)", res["vectorized_speedup"]],
            ["steady-state train-loop speedup", res["steady_state_loop_speedup"]],
            ["vectorised wall s", res["vectorized_wall_s"]],
            ["sequential wall s", res["sequential_wall_s"]],
            ["max abs. final eval return difference, vectorised vs sequential",
             f"{res['final_eval_return_max_abs_diff']:.2e}"],
        ]), "",
        (f"Update calls ({up['updates_per_call']} updates x {up['seeds']} seeds, batch "
         f"{up['batch_size']}, hidden {up['hidden']}), median seconds:"), "",
        md_table(["call", "seconds"], sorted(up["call_s"].items())), "",
        md_table(["ratio", "value"], [
            ["lax.map group vs sequential (f32)", up["map_vs_sequential_f32"]],
            ["jax.vmap group vs sequential (f32)", up["vmap_vs_sequential_f32"]],
            ["bf16 speedup (lax.map group)", up["bf16_speedup_map"]],
            ["bf16 speedup (sequential)", up["bf16_speedup_sequential"]],
            ["max rel. Q difference after the updates, bf16 vs f32",
             f"{up['q_max_rel_diff_bf16_vs_f32']:.2e}"],
        ]),
    ]
    rec.write(res, body)
    print("\n".join(body))


if __name__ == "__main__":
    main()
