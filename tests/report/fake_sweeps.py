"""A fake sweep for the HTML report tests: run dirs with real preset configs and hand-made
metrics, so every number the page shows is known in advance.

- PointReacher (thesis 001 Fig 3.4): relabelers none / random / her / advantage / air, 5 seeds;
  seed s's last eval return is ``OFFSET[relabeler] + FINAL_SPREAD[s]``.
- SnakeGather (Table 2.1 / 2.2): ppo, hippo-p10 and hippo ``-quick`` presets, 2 seeds, with a
  ``transfer.json`` for every run and a ``skill_diversity.json`` for the HiPPO runs, both in an
  extra folder (what ``taskrl transfer`` / ``taskrl skills --out`` write).
- ML10 (thesis 003 Fig 5.3): demo and rewards ``-quick`` presets, 2 seeds, with train / test
  trial success per trial index and per task.
- one run without any evaluation.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, replace
from pathlib import Path

import yaml

from taskrl.presets import get_preset

OFFSET = {"none": 0.0, "random": 1.0, "her": 2.0, "advantage": 3.0, "air": 4.0}
FINAL_SPREAD = [0.0, 1.0, 2.0, 3.0, 16.0]
"""IQM of OFFSET + these = OFFSET + 2 (the middle three of five); the mean is OFFSET + 4.4."""
GH_STEPS = [0, 250, 500, 750, 1000]
TRANSFER = {"initial": 4.0, "mass": 3.0, "damping": 3.5, "inertia": 2.0, "friction": 5.0}
"""Mean return per env of every Gather run in transfer.json (ppo runs: these minus 1)."""
SKILLS = {"cos_traj": (0.91, 0.02), "eps": (0.15, 0.05), "pi_z": (0.35, 0.06)}
ML10_TASKS = ["reach-v3", "push-v3", "pick-place-v3"]


def write_run(d: Path, preset: str, seed: int, rows: list[dict]) -> Path:
    d.mkdir(parents=True)
    cfg = replace(get_preset(preset), seed=seed).to_dict()
    (d / "config.yaml").write_text(yaml.safe_dump(cfg, sort_keys=False))
    (d / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    return d


def _gh_rows(relabeler: str, seed: int) -> list[dict]:
    final = OFFSET[relabeler] + FINAL_SPREAD[seed]
    rows = []
    for i, step in enumerate(GH_STEPS):
        rows.append({"env_steps": step, "loop": i, "q_loss": 1.0})
        rows.append({"env_steps": step, "loop": i, "eval_return": final * step / GH_STEPS[-1]})
    return rows


def _gather_rows(seed: int, scale: float) -> list[dict]:
    return [{"env_steps": 20480 * i, "loop": i, "eval_return": scale * i / 4 + 0.1 * seed}
            for i in range(5)]


def _ml10_rows(seed: int, train: float, test: float) -> list[dict]:
    rows = []
    for i in range(4):
        f = i / 3
        row = {"env_steps": 50_000 * i, "loop": i, "eval_return": 100 * f}
        for split, level in (("train", train), ("test", test)):
            s = level * f
            row[f"eval/{split}/success"] = s
            row[f"eval/{split}/return"] = 100 * f
            for t in range(3):  # later trials slightly worse, as thesis 003 Fig 5.4 notes
                row[f"eval/{split}/success/trial_{t}"] = max(0.0, s - 0.05 * t * f)
                row[f"eval/{split}/steps_to_success/trial_{t}"] = 100.0
            for k, task in enumerate(ML10_TASKS):
                row[f"eval/{split}/success/{task}"] = min(1.0, s * (0.8 + 0.2 * k) + 0.01 * seed)
        rows.append(row)
    return rows


@dataclass
class FakeSweep:
    root: Path
    extra: Path
    gather_runs: dict[str, list[Path]]
    html: Path | None = None


def build_fake_sweep(base: Path) -> FakeSweep:
    root = base / "fake-sweep"
    root.mkdir(parents=True)
    for rel in OFFSET:
        for s in range(len(FINAL_SPREAD)):
            write_run(root / f"gh-pointreacher-{rel}" / f"seed{s}", f"gh-pointreacher-{rel}", s,
                      _gh_rows(rel, s))
    gather: dict[str, list[Path]] = {}
    for preset, scale in (("ppo-snakegather-quick", 2.0), ("hippo-p10-snakegather-quick", 3.0),
                          ("hippo-snakegather-quick", 4.0)):
        gather[preset] = [write_run(root / preset / f"seed{s}", preset, s, _gather_rows(s, scale))
                          for s in range(2)]
    for preset, train, test in (("ml10-demo-quick", 0.9, 0.5), ("ml10-rewards-quick", 0.6, 0.2)):
        for s in range(2):
            write_run(root / preset / f"seed{s}", preset, s, _ml10_rows(s, train, test))
    write_run(root / "gh-pointreacher-air-late" / "seed9", "gh-pointreacher-air", 9,
              [{"env_steps": 20, "loop": 1, "q_loss": 2.0}])
    (root / "sweep.json").write_text(json.dumps(  # taskrl.sweeps.plan's format 1
        {"taskrl_sweep": 1, "preset": "mixed (test fixture)", "grid": {}, "seeds": [0, 1],
         "backend": "local", "trials": [
             {"name": "seed0", "run_dir": "seed0", "seed": 0, "params": {}, "state": "done",
              "attempts": 1, "eval_return": 4.0, "error": None},
             {"name": "seed9", "run_dir": "seed9", "seed": 9, "params": {}, "state": "failed",
              "attempts": 3, "eval_return": None, "error": "exit code 1; see seed9.log"}]}))

    extra = base / "results"
    extra.mkdir()
    runs = []
    for preset, dirs in gather.items():
        minus = 1.0 if preset.startswith("ppo") else 0.0
        for d in dirs:
            rows = [{"perturbation": k if k == "initial" else f"{k} ×1.5",
                     "kind": None if k == "initial" else k, "factor": 1.5,
                     "return_mean": v - minus, "return_std": 0.1, "change_pct": 0.0,
                     "changed_entries": 3, "returns": [v - minus]} for k, v in TRANSFER.items()]
            runs.append({"name": d.name, "run_dir": str(d), "algo": "x", "env": "SnakeGather",
                         "env_steps": 81920, "rows": rows})
    (extra / "transfer.json").write_text(json.dumps({"episodes": 25, "seed": 0, "runs": runs}))
    skills = [{"run_dir": str(d), "env": "SnakeGather", "algorithm": p,
               **{f"{k}_mean": m for k, (m, _) in SKILLS.items()},
               **{f"{k}_std": sd for k, (_, sd) in SKILLS.items()}}
              for p, dirs in gather.items() if p.startswith("hippo") for d in dirs]
    (extra / "skill_diversity.json").write_text(json.dumps(skills))
    return FakeSweep(root, extra, gather)
