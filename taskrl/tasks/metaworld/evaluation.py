"""Metrics for instruction episodes and a ``metaworld.evaluation`` adapter (thesis 003, §5.2).

* :func:`run_episodes` plays an agent in an :class:`InstructionEpisodeEnv` (optionally every
  class × a fixed set of goals) and returns one :class:`EpisodeRecord` per episode.
* :func:`summarize` → the thesis's metrics: average trial success (Figures 5.3, 5.5, 5.6) per
  task and per trial index, and steps until success per trial index (Figure 5.4; a failed
  trial counts as the full trial length).
* :class:`MetaLearningAdapter` lets an agent trained on our observations be scored by
  ``metaworld.evaluation.metalearning_evaluation`` on Meta-World's own vector envs (see its
  docstring for what it does to bridge the two episode formats).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from taskrl.tasks.metaworld.demos import run_demo, scripted_policy

__all__ = [
    "EpisodeRecord",
    "MetaLearningAdapter",
    "SteppedAgent",
    "bound_env_names",
    "eval_reset_options",
    "record_from_info",
    "run_episodes",
    "steps_to_success_per_trial",
    "success_per_task",
    "success_per_task_and_trial",
    "success_per_trial",
    "summarize",
]


@dataclass(frozen=True)
class EpisodeRecord:
    """Outcome of one instruction episode: ``successes`` / ``steps_to_success``: (n_trials,)."""

    task_name: str
    task_id: int
    successes: tuple[bool, ...]
    steps_to_success: tuple[int, ...]


def record_from_info(info: dict[str, Any]) -> EpisodeRecord:
    """The record of an episode from the ``info`` of its last step."""
    return EpisodeRecord(
        str(info["task_name"]),
        int(info["task_id"]),
        tuple(bool(x) for x in info["episode_successes"]),
        tuple(int(x) for x in info["episode_steps_to_success"]),
    )


def eval_reset_options(env: Any, n_episodes: int) -> list[dict[str, Any]]:
    """Reset options of the fixed evaluation set on ``env``'s split (thesis 003 §5.2): episode
    ``k`` plays class ``k mod C`` on goal ``k div C`` (in demo mode the next goal whose scripted
    demonstration succeeds), so every class is evaluated equally often."""
    classes = list(env.unwrapped.classes)
    return [{"task_name": classes[k % len(classes)], "task_index": k // len(classes),
             "next_goal_if_demo_fails": True} for k in range(n_episodes)]


def bound_env_names(env_name: str, n_envs: int) -> list[str]:
    """``n_envs`` instruction-env names, env ``i`` bound to class ``i mod C`` of its split
    (V-MPO's ``bind_tasks``: each env builds one class's MuJoCo envs; the class distribution
    equals uniform sampling per episode). ``n_envs`` must be a multiple of ``C``."""
    from taskrl.errors import TaskRLError
    from taskrl.tasks.registry import make_env, split_env_name, with_env_option

    if split_env_name(env_name)[0] == "ML1":  # one class, already named by its task option
        return [env_name] * n_envs
    probe = make_env(with_env_option(env_name, "task", 0)).unwrapped
    n_classes = len(probe.bench.split_classes(probe.split))
    if n_envs % n_classes:
        raise TaskRLError(f"bind_tasks needs n_envs to be a multiple of the {n_classes} "
                          f"{probe.split} classes, got {n_envs}")
    return [with_env_option(env_name, "task", i % n_classes) for i in range(n_envs)]


def success_per_task(records: Sequence[EpisodeRecord]) -> dict[str, float]:
    """Average trial success per task (over episodes and trials)."""
    out: dict[str, list[bool]] = {}
    for r in records:
        out.setdefault(r.task_name, []).extend(r.successes)
    return {k: float(np.mean(v)) for k, v in out.items()}


def success_per_trial(records: Sequence[EpisodeRecord]) -> np.ndarray:
    """Average success of the i-th trial: ``(n_trials,)``."""
    return np.mean([r.successes for r in records], axis=0).astype(np.float64)


def success_per_task_and_trial(records: Sequence[EpisodeRecord]) -> dict[str, np.ndarray]:
    """Average success per task and trial index: task → ``(n_trials,)``."""
    out: dict[str, list[tuple[bool, ...]]] = {}
    for r in records:
        out.setdefault(r.task_name, []).append(r.successes)
    return {k: np.mean(v, axis=0).astype(np.float64) for k, v in out.items()}


def steps_to_success_per_trial(records: Sequence[EpisodeRecord]) -> np.ndarray:
    """Mean agent steps until success per trial index (Figure 5.4): ``(n_trials,)``."""
    return np.mean([r.steps_to_success for r in records], axis=0).astype(np.float64)


def summarize(records: Sequence[EpisodeRecord], prefix: str = "") -> dict[str, float]:
    """Flat metrics: ``success``, ``success/trial_<i>``, ``steps_to_success/trial_<i>``,
    ``success/<task>`` (each with ``prefix`` prepended, e.g. ``"test/"``)."""
    if not records:
        return {}
    out = {f"{prefix}success": float(np.mean([r.successes for r in records]))}
    for i, (s, n) in enumerate(
        zip(success_per_trial(records), steps_to_success_per_trial(records), strict=True)
    ):
        out[f"{prefix}success/trial_{i}"] = float(s)
        out[f"{prefix}steps_to_success/trial_{i}"] = float(n)
    for task, s in success_per_task(records).items():
        out[f"{prefix}success/{task}"] = s
    return out


def run_episodes(
    env: Any,
    act: Callable[[np.ndarray], np.ndarray],
    n_episodes: int | None = None,
    *,
    seed: int = 0,
    goals_per_task: int | None = None,
    reset_agent: Callable[[], None] | None = None,
) -> list[EpisodeRecord]:
    """Play episodes of an :class:`InstructionEpisodeEnv` with ``act(obs: (1, d)) -> (1, 4)``.

    With ``goals_per_task`` every class of the env is played on its first ``goals_per_task``
    goals (a fixed evaluation set); otherwise ``n_episodes`` episodes with sampled tasks.
    ``reset_agent`` is called before each episode (clear the agent's memory).
    """
    if goals_per_task is not None:
        plan: list[dict[str, Any] | None] = [
            {"task_name": name, "task_index": g}
            for name in env.classes
            for g in range(goals_per_task)
        ]
    else:
        plan = [None] * int(n_episodes or 0)
    records = []
    for k, options in enumerate(plan):
        if reset_agent is not None:
            reset_agent()
        obs, _ = env.reset(seed=seed + k, options=options)
        while True:
            action = np.asarray(act(obs[None]), np.float32).reshape(-1)
            obs, _, terminated, truncated, info = env.step(action)
            if terminated or truncated:
                records.append(record_from_info(info))
                break
    return records


class SteppedAgent(Protocol):
    """What :class:`MetaLearningAdapter` drives: a batched memory agent.

    ``act(obs: (B, d), active: (B,) bool) -> (B, 4)``: only rows with ``active`` advance their
    memory (the other rows' outputs are ignored); ``reset(mask: (B,) bool)`` clears the memory
    of the masked rows (a new instruction episode).
    """

    def act(self, obs: np.ndarray, active: np.ndarray) -> np.ndarray: ...

    def reset(self, mask: np.ndarray) -> None: ...


class MetaLearningAdapter:
    """``metaworld.evaluation.MetaLearningAgent`` around an agent trained on our episodes.

    ``metalearning_evaluation(adapter, envs, ...)`` runs Meta-World's protocol on its own
    vector envs (goal hidden, raw 39-d observations, each Meta-World episode = one of our
    trials). The adapter rebuilds our episode around it, per env:

    * ``init()`` (a new task per env) starts one of our episodes: memory cleared, and an
      instruction phase is played to the agent *inside the adapter* before its first action
      (demo: the scripted policy on a goal-observable copy of the env's current task, read
      from the env's ``_last_rand_vec``; language: a sentence with the env's goal). A trial
      that ends without success is again preceded by an instruction phase (§4.2).
    * Observations are rebuilt in our layout (``template.obs_slices``): phase 0, the trial
      time, the success flag / previous reward, the previous action.
    * Action repeat: the agent is queried every ``action_repeat`` raw env steps; in between
      its last action is repeated.
    * Success within a trial is read with the env's ``evaluate_state(obs, action)`` (the
      protocol gives the agent no ``info``), so ``envs`` must be a ``SyncVectorEnv`` whose
      sub-envs' ``unwrapped`` are Meta-World envs; the last step of an auto-reset episode is
      not seen (its observation is already the next episode's).
    * Trial ends come from ``step(timestep)`` (adaptation: terminated | truncated) or from
      ``reset(mask)`` (evaluation); ``adapt()`` does nothing: adaptation happens in memory.

    Meta-World's protocol plays ``adaptation_episodes`` (default 10) trials before scoring,
    more than the 3 of training; the agent's memory must cope with that.
    """

    def __init__(self, agent: SteppedAgent, envs: Any, template: Any) -> None:
        self.agent = agent
        self.envs = envs
        self.t = template
        self.n = int(envs.num_envs)
        self._demo_envs: dict[str, Any] = {}
        self.init()

    # --- per-env bookkeeping
    def init(self) -> None:
        self.agent.reset(np.ones(self.n, bool))
        self.trials_done = np.zeros(self.n, np.int64)
        self.need_instruction = np.full(self.n, self.t.mode != "rewards")
        self._new_trial(np.ones(self.n, bool))
        self.prev_reward = np.zeros(self.n, np.float32)

    def _new_trial(self, mask: np.ndarray) -> None:
        if not hasattr(self, "raw_step"):
            self.raw_step = np.zeros(self.n, np.int64)
            self.success = np.zeros(self.n, bool)
            self.last_action = np.zeros((self.n, 4), np.float32)
        self.raw_step[mask] = 0
        self.success[mask] = False
        self.last_action[mask] = 0.0

    def _end_trials(self, mask: np.ndarray) -> None:
        mask = mask & (self.raw_step > 0)
        self.trials_done[mask] += 1
        if self.t.mode != "rewards":
            self.need_instruction[mask] = ~self.success[mask]
        self._new_trial(mask)

    def reset(self, env_mask: np.ndarray) -> None:
        self._end_trials(np.asarray(env_mask, bool))

    def step(self, timestep: Any) -> None:
        self.prev_reward = np.asarray(timestep.reward, np.float32)
        self._end_trials(np.logical_or(timestep.terminated, timestep.truncated))

    def adapt(self) -> None:
        pass

    # --- instruction items for env i's current task
    def _sub_env(self, i: int) -> Any:
        return self.envs.envs[i].unwrapped

    def _instruction(self, i: int) -> np.ndarray:
        env = self._sub_env(i)
        name = _task_name_of(env)
        if self.t.mode == "demo":
            demo_env = self._demo_envs.get(name)
            if demo_env is None:
                demo_env = self._demo_envs[name] = type(env)()
            demo = run_demo(
                demo_env, _observable_task(name, env), scripted_policy(name),
                every=self.t.demo_every, max_steps=self.t.demo_max_steps,
                stop_on_success=self.t.demo_stop_on_success, show_goal=self.t.demo_show_goal,
                already_observable=True,
            )
            return demo.frames
        from taskrl.tasks.metaworld.language import encode_instruction, instruction_words

        words = instruction_words(name, self.t.np_random)
        return np.asarray(encode_instruction(words, env._get_pos_goal(), self.t.encoder))

    def _play_instructions(self) -> None:
        pending = {i: self._instruction(i) for i in np.flatnonzero(self.need_instruction)}
        self.need_instruction[:] = False
        s = self.t.obs_slices
        pos = 0
        while any(pos < len(v) for v in pending.values()):
            obs = np.zeros((self.n, self.t.obs_dim), np.float32)
            active = np.zeros(self.n, bool)
            for i, items in pending.items():
                if pos < len(items):
                    active[i] = True
                    obs[i, s["phase"]] = 1.0
                    obs[i, s["env" if self.t.mode == "demo" else "instruction"]] = items[pos]
            self.agent.act(obs, active)
            pos += 1

    def _trial_obs(self, raw_obs: np.ndarray) -> np.ndarray:
        s, T = self.t.obs_slices, self.t.trial_length
        out = np.zeros((self.n, self.t.obs_dim), np.float32)
        out[:, s["env"]] = raw_obs
        k = self.raw_step // self.t.action_repeat
        if self.t.time_feature == "trial":
            out[:, s["time"].start] = k / T
        else:
            out[:, s["time"].start] = (np.minimum(self.trials_done, self.t.n_trials - 1) * T + k) / (
                self.t.n_trials * T
            )
        if self.t.mode == "rewards":
            out[:, s["prev_reward"].start] = self.prev_reward
        else:
            out[:, s["success"].start] = self.success
        if "prev_action" in s:
            out[:, s["prev_action"]] = self.last_action
        return out

    def _act(self, raw_obs: np.ndarray) -> np.ndarray:
        raw_obs = np.asarray(raw_obs, np.float64)
        for i in np.flatnonzero(self.raw_step > 0):  # success of the state just reached
            _, info = self._sub_env(i).evaluate_state(raw_obs[i], self.last_action[i])
            self.success[i] |= bool(info["success"])
        if self.need_instruction.any():
            self._play_instructions()
        query = self.raw_step % self.t.action_repeat == 0
        if query.any():
            actions = np.asarray(self.agent.act(self._trial_obs(raw_obs), query), np.float32)
            self.last_action[query] = np.clip(actions[query], -1.0, 1.0)
        self.raw_step += 1
        return self.last_action.astype(np.float64)

    def adapt_action(self, observations: np.ndarray) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        return self._act(observations), {}

    def eval_action(self, observations: np.ndarray) -> np.ndarray:
        return self._act(observations)


def _task_name_of(env: Any) -> str:
    from metaworld.env_dict import ALL_V3_ENVIRONMENTS

    for name, cls in ALL_V3_ENVIRONMENTS.items():
        if isinstance(env, cls):
            return name
    raise TypeError(f"{type(env).__name__} is not a Meta-World v3 env")


def _observable_task(name: str, env: Any) -> Any:
    import pickle

    from metaworld.types import Task

    data = {"rand_vec": np.array(env._last_rand_vec), "env_cls": type(env),
            "partially_observable": False}
    return Task(env_name=name, data=pickle.dumps(data))
