"""Play a trained agent's evaluation episodes on instruction-episode envs, for the analyses.

The goal probe (:mod:`taskrl.analysis.goal_probe`) and the path analysis
(:mod:`taskrl.analysis.goal_paths`) both play the fixed evaluation set of
:func:`~taskrl.tasks.metaworld.evaluation.eval_reset_options` with a V-MPO agent's deterministic
online policy, ``batch`` envs in lockstep, and read something at every observation. This module
is that loop; each analysis passes an ``observe`` callback.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from taskrl.errors import TaskRLError


@dataclass
class Observation:
    """What ``observe`` sees before the agents act on one lockstep step.

    ``ids[i]`` is the episode index (into the evaluation set) of env ``i`` of the group;
    ``obs (n, obs_dim)`` its observation, ``infos[i]`` the info that came with it (``phase``,
    ``trial_index``, and at a trial's end ``trial_end`` / ``finished_trial`` /
    ``trial_success``); ``new_trial[i]`` marks the first observation of a trial (or of an
    instruction phase); ``active[i]`` is False once env ``i``'s episode has ended; ``cores`` each
    agent's core state before acting, ``first`` the reset flags the agents are given,
    ``obs_slices`` the env's named observation slices (``env``, ``phase``, ...) and ``envs``
    the group's instruction-episode envs (unwrapped), in the state the observations show."""

    ids: list[int]
    obs: np.ndarray
    infos: list[dict[str, Any]]
    new_trial: np.ndarray
    active: np.ndarray
    cores: list[Any]
    first: np.ndarray
    obs_slices: dict[str, slice]
    envs: list[Any]


@dataclass
class PlayedEpisodes:
    """The evaluation set that was played: goals ``(episodes, 3)``, each trial's success
    ``(episodes, n_trials)``, trials per episode, the env's mode (demo / language / rewards) and
    its observation slices (``obs_slices``)."""

    goals: np.ndarray
    successes: np.ndarray
    n_trials: int
    mode: str
    obs_slices: dict[str, slice]


def play_instruction_episodes(agents: Sequence[Any], env_name: str, episodes: int, seed: int,
                              observe: Callable[[Observation], None], batch: int = 10,
                              deterministic: bool = True) -> PlayedEpisodes:
    """Play ``episodes`` episodes of the fixed evaluation set on ``env_name`` (reset seeds
    ``seed + j``) with the first agent's online policy, its mean (``deterministic``) or samples
    from it (a numpy Generator seeded with ``seed``); every agent advances its memory on the
    same observations. ``observe`` is called once per lockstep step, before the agents act."""
    from taskrl.tasks.metaworld.evaluation import eval_reset_options
    from taskrl.tasks.registry import make_env

    envs = [make_env(env_name) for _ in range(min(batch, episodes))]
    try:
        inner = envs[0].unwrapped
        if not hasattr(inner, "goal"):
            raise TaskRLError(f"{env_name} is not an instruction-episode env (Meta-World "
                              "ML1 / ML10 / ML45): this analysis needs one")
        options = eval_reset_options(inner, episodes)
        n_trials = int(inner.n_trials)
        slices = dict(inner.obs_slices)
        rng = None if deterministic else np.random.default_rng(seed)
        goals = np.zeros((episodes, 3))
        successes = np.zeros((episodes, n_trials), bool)
        for start in range(0, episodes, len(envs)):
            ids = list(range(start, min(episodes, start + len(envs))))
            group = envs[:len(ids)]
            obs, infos = map(list, zip(*(e.reset(seed=seed + j, options=options[j])
                                         for e, j in zip(group, ids, strict=True)), strict=True))
            for e, j in zip(group, ids, strict=True):
                goals[j] = e.unwrapped.goal
            cores = [a.initial_core_state(len(ids)) for a in agents]
            first = np.ones(len(ids), bool)
            active = np.ones(len(ids), bool)
            new_trial = np.ones(len(ids), bool)
            while active.any():
                o = np.stack(obs).astype(np.float32)
                observe(Observation(ids, o, infos, new_trial, active, cores, first, slices,
                                    [e.unwrapped for e in group]))
                acts = []
                for a_i, agent in enumerate(agents):
                    act, cores[a_i] = agent.act(o, cores[a_i], first, rng,
                                                deterministic=deterministic, behaviour=False)
                    acts.append(act)
                actions = acts[0]
                first = np.zeros(len(ids), bool)
                new_trial = new_trial.copy()
                for i, e in enumerate(group):
                    if not active[i]:
                        continue
                    was_trial = infos[i]["phase"] == "trial"
                    obs[i], _, term, trunc, infos[i] = e.step(actions[i])
                    new_trial[i] = not was_trial or bool(infos[i].get("trial_end"))
                    active[i] = not (term or trunc)
                    if "episode_successes" in infos[i]:
                        successes[ids[i]] = infos[i]["episode_successes"]
        return PlayedEpisodes(goals, successes, n_trials, str(inner.mode), slices)
    finally:
        for e in envs:
            e.close()


@contextmanager
def instruction_run(run_dir: Path | str, analysis: str) -> Iterator[Any]:
    """Open a V-MPO run on instruction episodes read-only for ``analysis`` (its name in the
    error), closed on exit; anything else gives a one-line error."""
    from taskrl.run import Run
    from taskrl.trainers.vmpo import VMPOTrainer

    run = Run.open(Path(run_dir))
    try:
        tr = run.trainer
        if not isinstance(tr, VMPOTrainer) or not tr.instruction:
            raise TaskRLError(f"{run_dir} is not a V-MPO run on instruction episodes; {analysis} "
                              "reads a V-MPO agent on ML1 / ML10 / ML45")
        yield run
    finally:
        run.close()


__all__ = ["Observation", "PlayedEpisodes", "instruction_run", "play_instruction_episodes"]
