"""Sampler / learner overlap in the V-MPO trainer: loops per second with the learner in a second
thread (``concurrent_learner=True``) versus sequential, side by side in one process.

Config: GTrXL at the thesis size (6 layers, d_model 64, 4 heads, memory 64) on Ant-v5, 16 envs,
segments of 64, batch 16, replay ratio 4 (4 learner steps per loop), so that sampling and
learning take comparable time. Writes ``benchmarks/results/vmpo_concurrency.{json,md}``.

    python benchmarks/investigations/vmpo_concurrency.py [--loops 6] [--repeats 3]
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from dataclasses import replace
from pathlib import Path

from taskrl.config import VMPOConfig
from taskrl.trainers.vmpo import VMPOTrainer

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from _results import write_results

BASE = VMPOConfig(env="Ant-v5", core="gtrxl", d_model=64, core_layers=6, num_heads=4,
                  memory_len=64, n_envs=16, segment_length=64, batch_size=16, replay_ratio=4.0)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--loops", type=int, default=6)
    p.add_argument("--repeats", type=int, default=3)
    args = p.parse_args()
    trainers = {mode: VMPOTrainer(replace(BASE, concurrent_learner=mode == "concurrent").validate())
                for mode in ("sequential", "concurrent")}
    for tr in trainers.values():  # fill the replay and compile
        for _ in range(3):
            tr.train_loop()
    times: dict[str, list[float]] = {m: [] for m in trainers}
    for _ in range(args.repeats):
        for mode, tr in trainers.items():  # interleaved, so both see the same load
            t0 = time.perf_counter()
            for _ in range(args.loops):
                tr.train_loop()
            times[mode].append((time.perf_counter() - t0) / args.loops)
    env_steps = BASE.n_envs * BASE.segment_length
    res = {
        "config": {k: v for k, v in BASE.to_dict().items() if k in (
            "env", "core", "d_model", "core_layers", "memory_len", "n_envs", "segment_length",
            "batch_size", "replay_ratio")},
        "seconds_per_loop": {m: statistics.median(t) for m, t in times.items()},
        "env_steps_per_s": {m: env_steps / statistics.median(t) for m, t in times.items()},
        "load_average": os.getloadavg(), "date": time.strftime("%Y-%m-%d"),
        "command": f"python benchmarks/investigations/vmpo_concurrency.py --loops {args.loops} "
                   f"--repeats {args.repeats}",
    }
    res["speedup_concurrent_vs_sequential"] = (
        res["seconds_per_loop"]["sequential"] / res["seconds_per_loop"]["concurrent"])
    lines = [(f"`{res['command']}` ({res['date']}, load {res['load_average'][0]:.2f}); "
             "GTrXL 6×64 on Ant-v5, 16 envs × 64 steps + 4 learner steps of 16 × 65 per loop."), "",
             "| mode | s / loop | env steps/s (incl. learning) |", "|---|---|---|"]
    for m in trainers:
        lines.append(f"| {m} | {res['seconds_per_loop'][m]:.3f} | {res['env_steps_per_s'][m]:.0f} |")
    lines.append(f"\nSpeed-up: {res['speedup_concurrent_vs_sequential']:.2f}×")
    write_results("vmpo_concurrency", res, lines)
    print("\n".join(lines))


if __name__ == "__main__":
    main()
