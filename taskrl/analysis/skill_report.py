"""``taskrl skills RUN_DIR``: the skill-diversity check (thesis 001 Table 2.2) on a trained
HiPPO run.

Restores the run's latest checkpoint, collects one batch (``rollout_length`` × ``n_envs``
steps, as in training) with the stochastic hierarchy, cuts it into sub-trajectories at the
manager's decisions and computes :func:`taskrl.analysis.skill_diversity.skill_diversity` with
the agent's own networks on the observations it saw (normalised as the agent normalises them).
Writes ``RUN_DIR/eval/skill_diversity.{json,md}``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from taskrl.analysis.skill_diversity import (
    format_table,
    skill_diversity,
    subtrajectories_from_rollout,
)
from taskrl.errors import TaskRLError
from taskrl.outputs import refuse_overwrite


@dataclass
class SkillReport:
    rows: list[dict[str, Any]]
    markdown: str
    json_path: Path
    md_path: Path


def skill_diversity_of_run(run_dir: Path, seed: int = 123) -> dict[str, Any]:
    """Table 2.2's statistics for the latest checkpoint of the HiPPO run in ``run_dir``."""
    from taskrl.checkpoint import list_checkpoints
    from taskrl.run import Run
    from taskrl.trainers.hippo import HiPPOTrainer

    run = Run.open(Path(run_dir))  # read-only: the run dir is never changed
    trainer = run.trainer
    if not isinstance(trainer, HiPPOTrainer):
        raise TaskRLError(f"{run_dir} is a {run.config.algo} run; `taskrl skills` needs a "
                          "hippo run (a manager and skills)")
    if not list_checkpoints(run.ckpt_dir):
        raise TaskRLError(f"{run_dir} has no checkpoint; train it first")
    trainer.rng = np.random.default_rng(seed)
    trainer.commitment.rng = trainer.rng
    rollout, _ = trainer.collect_rollout()
    agent = trainer.agent
    x = np.asarray(agent._norm(agent.state.obs_norm, rollout["obs"]))
    batch = subtrajectories_from_rollout(
        rollout["decision"], rollout["dones"] > 0, rollout["z"], x,
        x[..., : agent.robot_obs_dim], rollout["time_remaining"], rollout["actions"],
        max_len=run.config.p_max)
    stats = skill_diversity(agent.manager.apply, agent.state.manager, agent.skills.apply,
                            agent.state.skills, batch)
    return {"run_dir": str(run_dir), "env": run.config.env, "algorithm": run.config.preset,
            "env_steps": trainer.env_steps, **stats}


def write_skill_report(run_dirs: list[str | Path], out: str | Path | None = None,
                       force: bool = False) -> SkillReport:
    """One Table 2.2 row per run; files go to ``out`` (default: the first run's ``eval/``); an
    existing output is replaced only with ``force``."""
    out_dir = Path(out) if out else Path(run_dirs[0]) / "eval"
    json_path, md_path = out_dir / "skill_diversity.json", out_dir / "skill_diversity.md"
    refuse_overwrite([json_path, md_path], force, "taskrl skills")
    rows = [skill_diversity_of_run(Path(d)) for d in run_dirs]
    out_dir.mkdir(parents=True, exist_ok=True)
    table = format_table(rows, env_header="Env")
    share = format_table(rows, prob="share", env_header="Env")
    markdown = (f"{table}\n\nThe same with per-step shares π_l(a|s,z') / Σ_j π_l(a|s,z_j) in "
                f"[0, 1] instead of densities:\n\n{share}\n")
    json_path.write_text(json.dumps(rows, indent=2))
    md_path.write_text(markdown)
    return SkillReport(rows, markdown, json_path, md_path)
