"""Does the agent head for the hidden goal, or sweep the workspace? The hand's paths per trial.

The goal probe (:mod:`taskrl.analysis.goal_probe`) asks whether the memory *carries* the goal at
a trial's start. A trial can also succeed without that: on Meta-World ``reach`` a trial
succeeds when the hand passes within 0.05 of the goal at any step, so a path that sweeps much
of the goal region succeeds on many goals it knows nothing about, and a rewards-only agent
sees the dense reward (the negative distance, shaped) in its observation and can home in
within the trial. The hand's path tells these apart (issue 36's "why", thesis 003 Fig 5.3):

1. play the fixed evaluation set of ``split`` with the run's deterministic policy
   (:func:`~taskrl.analysis.instruction_play.play_instruction_episodes`) and record the TCP
   centre (between the fingers: what reach's success measures) at every trial observation:
   ``(episodes, n_trials, steps, 3)``;
2. per trial ``k`` score each path against **its own goal** and against **every other
   episode's goal** (the control: where the same path would have been judged had the goal been
   elsewhere; the goals are the evaluation set's own, so they share its distribution):

   - ``hit_own`` / ``hit_other``: the share of (path, goal) pairs whose path comes within
     ``radius`` of the goal at some recorded step;
   - ``min_dist_own`` / ``min_dist_other``: the mean closest approach;
   - ``final_dist_own`` / ``final_dist_other``: the mean distance at the trial's last recorded
     step (a policy that stops where it succeeded, or homes in, ends near its own goal);
   - ``success``: the trials' own success (``info["success"]`` at any env step, which also sees
     the action repeat's intermediate step, so it can exceed ``hit_own`` slightly).

A policy that knows (or finds) its goal has ``hit_own`` far above ``hit_other``; a sweep that
ignores the goal has ``hit_own ≈ hit_other`` (its successes come from coverage), and
``final_dist_own < final_dist_other`` with equal hit rates is a sweep that stops on success.

The scores read the TCP, which is what reach's success measures; on classes whose goal is where
an object must go (push, pick-place) they say where the hand went, not the object.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from taskrl.errors import TaskRLError

SUCCESS_RADIUS = 0.05
"""Meta-World v3 reach: success when the TCP is within 0.05 of the goal."""
DEFAULT_SEED = 41_000_000
"""Reset seeds of the path analysis' episodes: ``DEFAULT_SEED + j``."""


def trial_paths(agent: Any, env_name: str, episodes: int, seed: int, batch: int = 10,
                deterministic: bool = False) -> tuple[np.ndarray, np.ndarray, np.ndarray, str]:
    """The TCP position at every trial observation (module docstring, step 1).

    Returns ``paths (episodes, n_trials, steps, 3)`` (a trial's observations from its first to
    the one before its end: the position after the trial's last action is not observed), the
    goals ``(episodes, 3)``, the trial successes ``(episodes, n_trials)`` and the env's mode."""
    from taskrl.analysis.instruction_play import Observation, play_instruction_episodes

    steps: dict[tuple[int, int], list[np.ndarray]] = {}

    def observe(view: Observation) -> None:
        for i, info in enumerate(view.infos):
            if view.active[i] and info["phase"] == "trial":
                steps.setdefault((view.ids[i], info["trial_index"]), []).append(
                    view.envs[i].tcp_position)

    played = play_instruction_episodes([agent], env_name, episodes, seed, observe, batch,
                                       deterministic)
    length = min(len(v) for v in steps.values())
    paths = np.array([[np.stack(steps[j, k][:length]) for k in range(played.n_trials)]
                      for j in range(episodes)], np.float64)
    return paths, played.goals, played.successes, played.mode


def path_scores(paths: np.ndarray, goals: np.ndarray, radius: float = SUCCESS_RADIUS
                ) -> dict[str, float]:
    """Module docstring, step 2, for one trial: ``paths (N, T, 3)``, ``goals (N, 3)``.

    Own goal: path ``j`` against goal ``j``; other goals: path ``j`` against goal ``m`` for
    every ``m ≠ j`` (N (N − 1) pairs)."""
    paths, goals = np.asarray(paths, np.float64), np.asarray(goals, np.float64)
    n = len(goals)
    if n < 2 or paths.shape[0] != n:
        raise TaskRLError(f"path scores need one path per goal and at least 2 goals, got "
                          f"{paths.shape[0]} paths and {n} goals")
    # dist[j, m, t] = |hand_j(t) − goal_m|
    dist = np.linalg.norm(paths[:, None, :, :] - goals[None, :, None, :], axis=-1)
    closest, final = dist.min(-1), dist[:, :, -1]
    own = np.eye(n, dtype=bool)
    return {
        "hit_own": float((closest[own] < radius).mean()),
        "hit_other": float((closest[~own] < radius).mean()),
        "min_dist_own": float(closest[own].mean()),
        "min_dist_other": float(closest[~own].mean()),
        "final_dist_own": float(final[own].mean()),
        "final_dist_other": float(final[~own].mean()),
        "path_length": float(np.linalg.norm(np.diff(paths, axis=1), axis=-1).sum(-1).mean()),
    }


def paths_run(run_dir: Path | str, split: str = "test", episodes: int = 30,
              seed: int = DEFAULT_SEED, radius: float = SUCCESS_RADIUS,
              deterministic: bool | None = None) -> dict[str, Any]:
    """The path analysis of a V-MPO run on instruction episodes (module docstring): one row of
    :func:`path_scores` per trial, with the trials' ``success``. The policy is the one the
    run's evaluation plays (``eval_deterministic``) unless ``deterministic`` says otherwise."""
    from taskrl.analysis.instruction_play import instruction_run
    from taskrl.tasks.registry import with_env_option

    with instruction_run(run_dir, "the path analysis") as run:
        tr = run.trainer
        env_name = with_env_option(run.config.env, "split", split)
        if deterministic is None:
            deterministic = bool(run.config.eval_deterministic)
        paths, goals, successes, mode = trial_paths(tr.agent, env_name, episodes, seed,
                                                    deterministic=deterministic)
        rows = [{"trial": k, "success": float(successes[:, k].mean()),
                 **path_scores(paths[:, k], goals, radius)} for k in range(paths.shape[1])]
        return {"run_dir": str(run_dir), "env": env_name, "mode": mode, "split": split,
                "episodes": episodes, "seed": seed, "radius": radius,
                "policy": "mean" if deterministic else "sampled",
                "env_steps": tr.env_steps, "steps_per_trial_recorded": int(paths.shape[2]),
                "trials": rows}


def paths_markdown(res: dict[str, Any]) -> str:
    lines = [(f"Hand paths of `{res['run_dir']}` ({res['mode']}, {res['env']}, "
              f"{res['env_steps']} env steps, {res['policy']} actions), {res['episodes']} "
              "episodes: each trial's path "
              f"scored against its own goal and against the other episodes' goals (radius "
              f"{res['radius']})."), "",
             ("| trial | success | hit own goal | hit other goals | closest own / other | "
              "final distance own / other | path length |"), "|---|---|---|---|---|---|---|"]
    lines += [f"| {r['trial']} | {r['success']:.2f} | {r['hit_own']:.2f} | {r['hit_other']:.2f} "
              f"| {r['min_dist_own']:.3f} / {r['min_dist_other']:.3f} | "
              f"{r['final_dist_own']:.3f} / {r['final_dist_other']:.3f} | "
              f"{r['path_length']:.2f} |" for r in res["trials"]]
    return "\n".join(lines) + "\n"


def write_goal_paths(run_dir: Path | str, out: Path | str, split: str = "test",
                     episodes: int = 30, seed: int = DEFAULT_SEED, force: bool = False,
                     deterministic: bool | None = None) -> Any:
    """:func:`paths_run`, then ``goal_paths.{json,md}`` in ``out`` (never in the run dir)."""
    from taskrl.analysis.output import AnalysisOutput, check_outputs, results_dir, write_json_md

    out_dir = results_dir(run_dir, out, "taskrl paths")
    check_outputs(out_dir, ["goal_paths.json", "goal_paths.md"], force, "taskrl paths")
    res = paths_run(run_dir, split, episodes, seed=seed, deterministic=deterministic)
    md = paths_markdown(res)
    json_path, md_path, _ = write_json_md(out_dir, "goal_paths", res, md)
    return AnalysisOutput(json_path, md_path, md, res)


__all__ = ["DEFAULT_SEED", "SUCCESS_RADIUS", "path_scores", "paths_markdown", "paths_run",
           "trial_paths", "write_goal_paths"]
