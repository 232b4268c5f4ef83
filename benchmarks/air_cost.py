"""AIR's cost at T = 1000, K = 100, N = 500 on the HalfCheetah preset (issue 12 item 6).

Thesis 001 §3.4: AIR needs O(NT) reward evaluations per candidate and new trajectory; with
K = 100 candidates, N = 500 cached trajectories and T = 1000 steps that is 5·10⁷ rewards per
trajectory. HalfCheetahMultiObjective's reward is linear in z (r = z · φ), so AIR's linear fast
path (taskrl/relabel/base.py) scores the K × N returns as w(v) · Φ(τ) with each trajectory's
discounted feature sum Φ computed once. ``--preset gh-antdirection-air`` measures the
compact-input path (AntDirection's reward is not linear in z; its 3 reward inputs per step are
cached instead of the 105-d observations).

How it is measured: a ``HindsightTrainer`` at the preset's settings (``gh-halfcheetahmultiobjective-air``:
256-256 SAC, batch 256, 100 updates per 1000-step loop, K = 100, N = 500). The AIR cache and
the replay buffer are first filled with ``cache_size`` episodes of the untrained policy (no
relabeling, no updates: the same buffers as training loops would leave, minus the learning),
then ``warm`` loops compile everything and ``loops`` loops are timed. Per loop: the wall clock
of ``train_loop`` and the trainer's ``time/collect_s`` / ``time/relabel_s`` / ``time/update_s``
(relabel = ``select`` plus storing the relabeled copies in the replay and the cache).
``air_fraction_of_wallclock`` = Σ relabel / Σ loop wall clock (goal ≤ 0.10). The same trainer
then runs ``generic_loops`` loops with the fast path off (the K × N × T XLA reward call), for
comparison on the same machine state.

    python benchmarks/air_cost.py            # 500 real episodes, 8 timed loops (~5 min)
    python benchmarks/air_cost.py --quick    # 5 real episodes copied to fill N = 500, 2 loops
    python benchmarks/air_cost.py --preset gh-antdirection-air --fill 100   # -> air_cost_<preset>
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from _results import Recorder, md_table

PRESET = "gh-halfcheetahmultiobjective-air"


def prefill(trainer, n_real: int) -> int:
    """Fill the cache (N slots) and the replay (original z only) with ``n_real`` episodes of
    the current policy; if ``n_real`` < N, the cache is topped up with copies of them (AIR's
    cost does not depend on what the trajectories contain). Returns the env steps collected."""
    from taskrl.rollout import collect_episode

    fam, steps, trajs = trainer.family, 0, []
    for _ in range(n_real):
        z = fam.sample_tasks(trainer.rng, 1)[0]
        traj, _ = collect_episode(fam, trainer.agent, z, trainer.rng)
        trainer.buffer.add_trajectory(fam, traj, [traj.z])
        trainer.cache.add(traj)
        trajs.append(traj)
        steps += len(traj)
    i = 0
    while trainer.cache.size < trainer.cache.capacity:
        trainer.cache.add(trajs[i % len(trajs)])
        i += 1
    trainer.env_steps += steps
    trainer.episodes += n_real
    return steps


def timed_loops(trainer, n: int, select_times: list[float]) -> list[dict[str, float]]:
    rows = []
    for _ in range(n):
        before = len(select_times)
        t0 = time.perf_counter()
        m = trainer.train_loop()
        wall = time.perf_counter() - t0
        rows.append({"wall_s": wall, "collect_s": m.get("time/collect_s", float("nan")),
                     "relabel_s": m.get("time/relabel_s", sum(select_times[before:])),
                     "update_s": m.get("time/update_s", float("nan")),
                     "select_s": sum(select_times[before:])})
    return rows


def summarize(rows: list[dict[str, float]]) -> dict[str, float]:
    tot = {k: float(sum(r[k] for r in rows)) for k in rows[0]}
    return {**{f"{k}_per_loop": v / len(rows) for k, v in tot.items()},
            "loops": len(rows), "air_fraction_of_wallclock": tot["relabel_s"] / tot["wall_s"],
            "select_fraction_of_wallclock": tot["select_s"] / tot["wall_s"]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--preset", default=PRESET)
    ap.add_argument("--loops", type=int, default=None)
    ap.add_argument("--fill", type=int, default=None,
                    help="real episodes collected for the cache (default: N; --quick: 5); the "
                    "rest of the N slots are copies of them")
    args = ap.parse_args()
    name = "air_cost" if args.preset == PRESET else f"air_cost_{args.preset}"
    rec = Recorder(name + ("_quick" if args.quick else ""))

    from taskrl.presets import get_preset
    from taskrl.relabel.base import compact_reward, linear_reward
    from taskrl.trainers.hindsight import HindsightTrainer

    cfg = get_preset(args.preset)
    trainer = HindsightTrainer(cfg)
    air = trainer.relabeler
    select_times: list[float] = []
    real_select = air.select

    def timed_select(trajs, ctx):
        t0 = time.perf_counter()
        out = real_select(trajs, ctx)
        select_times.append(time.perf_counter() - t0)
        return out

    air.select = timed_select  # instance attribute: the trainer calls it as before
    n_real = args.fill or (5 if args.quick else cfg.cache_size)
    loops = args.loops or (2 if args.quick else 8)
    generic_loops = 1 if args.quick else 3
    t0 = time.perf_counter()
    steps = prefill(trainer, n_real)
    fill_s = time.perf_counter() - t0
    assert trainer.cache.size == cfg.cache_size and trainer.env_steps >= cfg.warmup_steps
    timed_loops(trainer, 2, select_times)  # warm-up: JIT of update_many, act, value
    fast = summarize(timed_loops(trainer, loops, select_times))
    diagnostics = air.diagnostics()
    path = ("linear fast path" if linear_reward(trainer.family) is not None else
            "compact-input path" if compact_reward(trainer.family) is not None else
            "generic XLA path")
    has_fast = path != "generic XLA path"
    if has_fast:  # the same trainer with the fast paths off, for comparison
        air.linear = air.compact = False
        timed_loops(trainer, 1, select_times)  # compile the generic (K, 1 + N, T) XLA call
        generic = summarize(timed_loops(trainer, generic_loops, select_times))
    else:
        generic = fast  # the family declares neither: AIR ran the generic path
    horizon = trainer.family.horizon
    payload = {
        "preset": args.preset, "quick": args.quick, "env": cfg.env, "air_path": path,
        "linear_fast_path_available": linear_reward(trainer.family) is not None,
        "T": horizon, "K": cfg.n_candidates, "N": cfg.cache_size,
        "hidden": list(cfg.hidden), "updates_per_loop": cfg.updates_per_loop,
        "batch_size": cfg.batch_size, "steps_per_loop": cfg.steps_per_loop,
        "prefill_real_episodes": n_real, "prefill_env_steps": steps, "prefill_s": fill_s,
        "air_fraction_of_wallclock": fast["air_fraction_of_wallclock"],
        "fast_path": fast, "generic_path": generic,
        "select_speedup_fast_vs_generic": generic["select_s_per_loop"]
        / max(fast["select_s_per_loop"], 1e-12),
        "diagnostics_last_loop": diagnostics,
    }
    rows = [(name, f"{s['wall_s_per_loop']:.3f}", f"{s['collect_s_per_loop']:.3f}",
             f"{s['update_s_per_loop']:.3f}", f"{s['select_s_per_loop'] * 1e3:.1f}",
             f"{s['relabel_s_per_loop'] * 1e3:.1f}", f"{s['air_fraction_of_wallclock']:.4f}",
             s["loops"])
            for name, s in (((path, fast), ("generic XLA path", generic)) if has_fast
                            else ((path, fast),))]
    body = [
        f"AIR at T = {horizon}, K = {cfg.n_candidates}, N = {cfg.cache_size} on `{args.preset}` "
        f"({cfg.env}; SAC {'-'.join(map(str, cfg.hidden))}, batch {cfg.batch_size}, "
        f"{cfg.updates_per_loop} updates per {cfg.steps_per_loop}-step loop). Cache and replay "
        f"filled with {n_real} episodes of the untrained policy"
        + (" (copied to fill N)" if n_real < cfg.cache_size else "")
        + "; 2 warm-up loops, then timed loops. relabel = `select` + storing the relabeled "
        "copies (the trainer's `time/relabel_s`).",
        "",
        f"**air_fraction_of_wallclock = {fast['air_fraction_of_wallclock']:.4f}** (goal ≤ 0.10)",
        "",
        md_table(("AIR path", "loop s", "collect s", "update s", "select ms", "relabel ms",
                  "relabel / loop", "loops"), rows),
        "",
        (f"select: the {path} is {payload['select_speedup_fast_vs_generic']:.0f}× faster than "
         "the generic path on the same trainer." if has_fast else
         f"{cfg.env} declares neither reward_features nor reward_inputs: AIR has only the "
         "generic path."),
    ]
    rec.write(payload, body)
    print(f"air_fraction_of_wallclock {fast['air_fraction_of_wallclock']:.4f} (generic path "
          f"{generic['air_fraction_of_wallclock']:.4f})")


if __name__ == "__main__":
    main()
