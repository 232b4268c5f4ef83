"""Does the agent's memory carry the hidden goal? A linear probe on its core features.

Thesis 003's claim is that an instruction (a demonstration or a sentence) tells the agent the
task, so an instruction-conditioned agent should know the goal when its first trial starts,
while a rewards-only agent can only learn it by exploring. Meta-World's ML1 hides the goal
position from the trial observations, so whether the memory carries it can be measured
directly (issue 36's decisive check):

1. play ``episodes`` instruction episodes of a trained V-MPO run (the fixed evaluation set of
   :func:`~taskrl.tasks.metaworld.evaluation.eval_reset_options` on ``split``, deterministic
   policy) and record the core's features (:meth:`VMPOAgent.core_features`, what the policy
   heads read) at the first step of every trial ``k``, with the episode's goal position;
2. per trial start ``k``, fit a ridge regression features → goal and score it by its R² on
   held-out episodes (``folds``-fold cross-validation, the ridge strength chosen inside each
   training fold by an inner cross-validation, features standardised on the training fold);
   R² is ``1 − Σ (y − ŷ)² / Σ (y − ȳ)²`` over the three coordinates pooled, so 1 decodes the
   goal exactly and ≤ 0 is no better than the mean goal;
3. the same probe on two controls: the features of an **untrained** network of the same
   configuration on the same episodes (what the architecture alone passes through, e.g. a
   demonstration's last frames show the hand at the goal), and the trained features with the
   goals **shuffled** across episodes (the probe's own overfitting; ≈ 0 or below).

A memory that carries the goal shows R² near 1 at trial 0 for the instruction modes and well
above both controls; a rewards-only agent's R² at trial 0 should be ≈ 0 (it has seen nothing
yet) and can rise at later trials if it learned to find and remember the goal.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from taskrl.errors import TaskRLError

RIDGE_GRID = (1e-2, 1e-1, 1.0, 10.0, 100.0, 1000.0)
"""Ridge strengths (on standardised features) the inner cross-validation chooses from."""
DEFAULT_SEED = 40_000_000
"""Reset seeds of the probe's episodes: ``DEFAULT_SEED + j`` (apart from the evaluation's)."""


def _folds(n: int, k: int, rng: np.random.Generator) -> list[np.ndarray]:
    return [f for f in np.array_split(rng.permutation(n), min(k, n)) if f.size]


def _ridge_fit(x: np.ndarray, y: np.ndarray, lam: float
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    mu, sd = x.mean(0), x.std(0)
    sd = np.where(sd > 1e-8, sd, 1.0)
    z = (x - mu) / sd
    y_mean = y.mean(0)
    w = np.linalg.solve(z.T @ z + lam * np.eye(z.shape[1]), z.T @ (y - y_mean))
    return mu, sd, w, y_mean


def _ridge_predict(fit: tuple[np.ndarray, ...], x: np.ndarray) -> np.ndarray:
    mu, sd, w, y_mean = fit
    return (x - mu) / sd @ w + y_mean


def _cv_predictions(x: np.ndarray, y: np.ndarray, folds: list[np.ndarray],
                    lam_of: Any) -> np.ndarray:
    pred = np.zeros_like(y)
    for held in folds:
        train = np.setdiff1d(np.arange(len(x)), held)
        lam = lam_of(x[train], y[train])
        pred[held] = _ridge_predict(_ridge_fit(x[train], y[train], lam), x[held])
    return pred


def r2_score(y: np.ndarray, pred: np.ndarray) -> float:
    """``1 − Σ (y − ŷ)² / Σ (y − ȳ)²`` over all coordinates pooled."""
    sst = float(np.sum((y - y.mean(0)) ** 2))
    return 1.0 - float(np.sum((y - pred) ** 2)) / sst if sst > 0 else float("nan")


def probe_r2(features: np.ndarray, goals: np.ndarray, folds: int = 5, seed: int = 0) -> float:
    """Held-out R² of a ridge probe ``features (N, d) → goals (N, 3)`` (module docstring,
    step 2): outer ``folds``-fold cross-validation; in each training fold the ridge strength
    of :data:`RIDGE_GRID` with the best inner ``folds``-fold R²."""
    x, y = np.asarray(features, np.float64), np.asarray(goals, np.float64)
    if len(x) < 2 * folds:
        raise TaskRLError(f"a {folds}-fold probe needs at least {2 * folds} episodes, got "
                          f"{len(x)}: pass more --episodes")
    rng = np.random.default_rng(seed)

    def best_lambda(xt: np.ndarray, yt: np.ndarray) -> float:
        inner = _folds(len(xt), folds, rng)
        scores = [r2_score(yt, _cv_predictions(xt, yt, inner, lambda *_, lam=lam: lam))
                  for lam in RIDGE_GRID]
        return RIDGE_GRID[int(np.nanargmax(scores))]

    return r2_score(y, _cv_predictions(x, y, _folds(len(x), folds, rng), best_lambda))


def trial_start_features(agents: list[Any], env_name: str, episodes: int, seed: int,
                         batch: int = 10) -> tuple[list[np.ndarray], np.ndarray, int, str]:
    """Play ``episodes`` episodes of the fixed evaluation set on ``env_name`` with the first
    agent's deterministic online policy (module docstring, step 1), ``batch`` envs in lockstep
    (:func:`~taskrl.analysis.instruction_play.play_instruction_episodes`).

    Returns, per agent, the core features at each trial's first step ``(episodes, n_trials,
    d)`` (every agent reads the same observations, those of the first agent's episodes), the
    goals ``(episodes, 3)``, ``n_trials`` and the env's mode (demo / language / rewards)."""
    from taskrl.analysis.instruction_play import Observation, play_instruction_episodes

    seen: list[dict[tuple[int, int], np.ndarray]] = [{} for _ in agents]

    def observe(view: Observation) -> None:
        starts = [i for i, info in enumerate(view.infos) if view.active[i]
                  and view.new_trial[i] and info["phase"] == "trial"]
        if not starts:
            return
        for a_i, agent in enumerate(agents):
            f = agent.core_features(view.obs, view.cores[a_i], view.first)
            for i in starts:
                seen[a_i][view.ids[i], view.infos[i]["trial_index"]] = f[i]

    played = play_instruction_episodes(agents, env_name, episodes, seed, observe, batch)
    feats = [np.stack([np.stack([s[j, k] for k in range(played.n_trials)])
                       for j in range(episodes)]).astype(np.float32) for s in seen]
    return feats, played.goals, played.n_trials, played.mode


def probe_run(run_dir: Path | str, split: str = "test", episodes: int = 50, folds: int = 5,
              seed: int = DEFAULT_SEED) -> dict[str, Any]:
    """The goal probe of a V-MPO run on instruction episodes (module docstring): per trial
    start ``k``, ``r2`` (trained features), ``r2_untrained`` and ``r2_shuffled_goals``."""
    from taskrl.agents.vmpo.agent import VMPOAgent
    from taskrl.analysis.instruction_play import instruction_run
    from taskrl.tasks.registry import with_env_option

    with instruction_run(run_dir, "the goal probe") as run:
        tr = run.trainer
        ag = tr.agent
        untrained = VMPOAgent(ag.obs_dim, ag.act_dim, ag.net, ag.settings, seed=run.config.seed + 1)
        env_name = with_env_option(run.config.env, "split", split)
        (trained, fresh), goals, n_trials, mode = trial_start_features(
            [ag, untrained], env_name, episodes, seed)
        shuffled = goals[np.random.default_rng(seed).permutation(len(goals))]
        rows = [{"trial": k, "r2": probe_r2(trained[:, k], goals, folds),
                 "r2_untrained": probe_r2(fresh[:, k], goals, folds),
                 "r2_shuffled_goals": probe_r2(trained[:, k], shuffled, folds)}
                for k in range(n_trials)]
        return {"run_dir": str(run_dir), "env": env_name, "mode": mode, "split": split,
                "episodes": episodes, "folds": folds, "seed": seed,
                "env_steps": tr.env_steps, "feature_dim": int(trained.shape[-1]),
                "goal_std": goals.std(0).tolist(), "trials": rows}


def probe_markdown(res: dict[str, Any]) -> str:
    lines = [(f"Goal probe of `{res['run_dir']}` ({res['mode']}, {res['env']}, "
             f"{res['env_steps']} env steps): ridge R² of the goal from the core's features at "
             f"each trial's first step, {res['episodes']} episodes, {res['folds']}-fold "
             "held-out."), "",
             "| trial | R² trained | R² untrained network | R² shuffled goals |",
             "|---|---|---|---|"]
    lines += [f"| {r['trial']} | {r['r2']:.2f} | {r['r2_untrained']:.2f} | "
              f"{r['r2_shuffled_goals']:.2f} |" for r in res["trials"]]
    return "\n".join(lines) + "\n"


def write_goal_probe(run_dir: Path | str, out: Path | str, split: str = "test",
                     episodes: int = 50, seed: int = DEFAULT_SEED, force: bool = False) -> Any:
    """:func:`probe_run`, then ``goal_probe.{json,md}`` in ``out`` (never in the run dir)."""
    from taskrl.analysis.output import AnalysisOutput, check_outputs, results_dir, write_json_md

    out_dir = results_dir(run_dir, out, "taskrl probe")
    check_outputs(out_dir, ["goal_probe.json", "goal_probe.md"], force, "taskrl probe")
    res = probe_run(run_dir, split, episodes, seed=seed)
    md = probe_markdown(res)
    json_path, md_path, _ = write_json_md(out_dir, "goal_probe", res, md)
    return AnalysisOutput(json_path, md_path, md, res)


__all__ = ["DEFAULT_SEED", "probe_markdown", "probe_r2", "probe_run", "r2_score",
           "trial_start_features", "write_goal_probe"]
