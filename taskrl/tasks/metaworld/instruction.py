"""Instruction episodes over Meta-World 3.x (thesis 003, §4.2 and Figure 4.1; §5.2).

**Episode** (Figure 4.1). ``reset`` samples a task: a class uniformly from the split (or the
class the env is bound to), then one of its 50 goals uniformly. The episode starts with an
*instruction phase*: one agent step per shown item (one demonstration frame, §4.4, or one
word, §4.3); the agent's actions are ignored and the rewards are 0. Then a *trial*: the agent
acts on the goal-hidden task env with action repeat 2 (§5.2) until Meta-World's
``max_path_length`` (500 env steps → 250 agent steps); success = any ``info["success"]`` in the
trial, and the trial always runs to its end (§5.2: "independent of whether the task was
solved"). A failed trial is followed by a new instruction phase, a successful one directly by
the next trial. The episode ends (``terminated=True``) after ``n_trials`` trials (default 3).
``mode="rewards"`` is the rewards-only baseline of §5.2.1: trials only, no instruction phase.

**Observation** — one flat float32 vector (sizes for the defaults; ``obs_slices`` names them)::

    [ env (39) | instruction (word_dim; language mode only, else absent) |
      phase (1) | time (1) | success-or-reward (1) | prev action (4; prev_action=True only) ]

* ``env``: in a trial, the Meta-World observation with the goal hidden (``obs[36:39] = 0``). In
  a demo instruction phase, the shown demonstration frame: an observation of the goal-observable
  copy, goal entries zeroed as in the trial (§4.4 "the same type of information as during the
  trial phase"; see :mod:`taskrl.tasks.metaworld.demos`). Zeros in a language phase.
* ``instruction``: language mode only (§4.3, appendix D): the word vector of the shown word
  (``goal_pos`` → the goal padded with zeros); zeros during trials. §4.2: "we concatenate an
  appropriately sized zero vector to the observations during one phase".
* ``phase``: 1 in an instruction phase, 0 in a trial (§4.4's binary phase flag).
* ``time``: ``time_feature="trial"``: (agent step in trial) / (agent steps per trial), 0 in
  instruction phases (§5.2). ``"episode"`` (the §5.2.2 ablation): (trial steps so far in the
  episode) / (n_trials × steps per trial), 0 in instruction phases; instruction phases have
  variable length, so only trial steps are counted.
* ``success-or-reward``: demo / language modes: 1 once the current trial has succeeded, else 0
  (0 in instruction phases) (§4.2). Rewards mode: the previous agent step's reward (summed over
  the action repeat; 0 at the episode's start), RL²-style (§5.2.1).
* ``prev action``: the previous trial action (clipped to [-1, 1]); zeros in instruction phases
  and at a trial's first step (§5.2.2 ablation).

The task id (``info["task_id"]``, attribute ``task_id``; ids are the index in
``benchmark.task_names``, ``num_tasks`` of them) is for PopArt only and is *not* in the
observation.

**info** at every step: ``task_id``, ``task_name``, ``phase`` (``"instruction"`` | ``"trial"``,
of the returned observation), ``trial_index`` (trials finished before the returned
observation), ``success`` (an ``info["success"]`` during this step's env steps; False in
instruction phases). At the step that ends a trial additionally ``trial_end=True``,
``finished_trial`` (its index), ``trial_success`` and ``trial_steps_to_success`` (agent steps
until the first success, or the trial length when it failed; Figure 5.4). At the episode's last
step ``episode_successes: (n_trials,) bool`` and ``episode_steps_to_success: (n_trials,) int``.
``reset``'s info has ``task_id``, ``task_name``, ``phase``, ``trial_index``,
``demo_retries`` (see below).

**Failed demonstrations.** A scripted policy that does not succeed would teach the wrong thing.
The demonstration (deterministic for a task, so computed once per episode and cached per
goal) is checked at ``reset``: if it failed, the env warns (once per class), counts it in
``demo_failures[class]``, and draws another goal of the same class, up to ``demo_retries``
times; a class that fails all of them is added to ``skipped_tasks`` (warning) and another class
is drawn. ``info["demo_retries"]`` at reset says how many demonstrations were rejected.

**Save / restore** (``taskrl.rollout.env_state``). ``model`` / ``data`` are the current class's
trial env, so ``get_env_state`` saves its MuJoCo integration state; ``get_extra_state`` holds
the episode bookkeeping (task, phase, counters, the instruction items, previous action / reward)
and the trial env's own step state (``curr_path_length``, frame-stacked ``_prev_obs``, …); the
env's ``np_random`` (which draws tasks and sentences) is saved by ``get_env_state``. Restoring
re-applies the task, resets the trial env (recomputing its reset-time attributes, which are
deterministic given the task) and then overwrites the step state, so the next steps are
bit-identical (tested).
"""

from __future__ import annotations

import math
import warnings
from typing import Any, ClassVar, Literal

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from taskrl.errors import TaskRLError
from taskrl.tasks.base import TaskStructure
from taskrl.tasks.metaworld.benchmark import (
    MetaWorldBenchmark,
    goal_observable_task,
    load_benchmark,
)
from taskrl.tasks.metaworld.demos import Demo, run_demo, scripted_policy

__all__ = ["MODES", "InstructionEpisodeEnv"]

MODES = ("demo", "language", "rewards")
ENV_OBS_DIM = 39
ACTION_DIM = 4
_STEP_STATE_ARRAYS = ("_prev_obs", "_last_stable_obs")


class InstructionEpisodeEnv(gym.Env[np.ndarray, np.ndarray]):
    """Instruction episodes over ML1 / ML10 / ML45 (thesis 003, §4.2, Figure 4.1); see module doc.

    Args:
        benchmark: ``"ML10"`` | ``"ML45"`` | ``"ML1"`` (with ``task`` = its class, e.g.
            ``reach-v3``: one class, hidden goals, the test split's goals differ), or a
            :class:`MetaWorldBenchmark` to share.
        split: ``"train"`` | ``"test"``: the classes episodes sample from.
        mode: ``"demo"`` (§4.4) | ``"language"`` (§4.3) | ``"rewards"`` (§5.2.1 baseline).
        n_trials: trials per episode (3 in §5.2).
        action_repeat: env steps per trial action (2 in §5.2).
        demo_every: keep every k-th demonstration observation (5 in appendix C).
        demo_max_steps: demonstration length cap in env steps (None: ``max_path_length``).
        demo_stop_on_success: end the demonstration at its first success.
        demo_show_goal: keep the goal entries in the shown frames (not the thesis's default).
        trial_show_goal: keep the goal entries in the trials' observations (Meta-World's
            goal-observable task): not in the thesis, an upper bound for the comparison, the
            same task with nothing left to infer (``ml1-<class>-goal-visible``).
        demo_retries: rejected demonstrations per class before the class is skipped.
        time_feature: ``"trial"`` (§5.2) | ``"episode"`` (§5.2.2 ablation).
        prev_action: append the previous action (§5.2.2 ablation).
        task: bind the env to one class (name, or index into the split's classes), as when
            each sampler env is bound to its task; None samples a class per episode.
        seed: seeds ``np_random`` at construction (``reset(seed=...)`` reseeds).
        benchmark_seed: the Meta-World benchmark seed (which 50 goals each class has).
        encoder: a word encoder object (``.dim``, ``.encode(words)``) for language mode.
        encoder_name: ``make_word_encoder`` name used when ``encoder`` is None (default
            ``DEFAULT_WORD_ENCODER``, the offline ``minilm``; the thesis's ``glove`` needs
            ``word_encoder_path``).
        word_encoder: registry-friendly alias of ``encoder_name`` (``ML10:word_encoder=glove``);
            wins when given.
        word_encoder_path: the encoder's file / directory: GloVe's ``glove.6B.50d.txt``
            (``path``) or a MiniLM model directory (``model_dir``).
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": []}

    def __init__(
        self,
        benchmark: str | MetaWorldBenchmark = "ML10",
        split: str = "train",
        mode: str = "demo",
        n_trials: int = 3,
        action_repeat: int = 2,
        demo_every: int = 5,
        demo_max_steps: int | None = None,
        demo_stop_on_success: bool = True,
        demo_show_goal: bool = False,
        trial_show_goal: bool = False,
        demo_retries: int = 5,
        time_feature: Literal["trial", "episode"] = "trial",
        prev_action: bool = False,
        task: str | int | None = None,
        seed: int | None = None,
        benchmark_seed: int = 0,
        encoder: Any = None,
        encoder_name: str | None = None,
        word_encoder: str | None = None,
        word_encoder_path: str | None = None,
    ) -> None:
        if mode not in MODES:
            raise TaskRLError(f"mode must be one of {MODES}, got {mode!r}")
        if time_feature not in ("trial", "episode"):
            raise TaskRLError(f"time_feature must be 'trial' or 'episode', got {time_feature!r}")
        if n_trials < 1 or action_repeat < 1 or demo_every < 1:
            raise TaskRLError("n_trials, action_repeat and demo_every must be >= 1")
        self._owns_bench = not isinstance(benchmark, MetaWorldBenchmark)
        # ML1: ``task`` names its one class (ML1:task=reach-v3), which is also the binding
        ml1_class = task if benchmark == "ML1" and isinstance(task, str) else None
        self.bench = (
            load_benchmark(benchmark, benchmark_seed, ml1_class)  # type: ignore[arg-type]
            if self._owns_bench
            else benchmark
        )
        self.split = split
        self.classes = list(self.bench.split_classes(split))
        if task is not None:
            name = self.classes[int(task)] if isinstance(task, int) else str(task)
            if name not in self.classes:
                raise TaskRLError(
                    f"{name!r} is not a {split} task of {self.bench.name}; "
                    f"tasks: {', '.join(self.classes)}"
                )
            self.classes = [name]
        self.mode = mode
        self.n_trials = int(n_trials)
        self.action_repeat = int(action_repeat)
        self.demo_every = int(demo_every)
        self.demo_max_steps = demo_max_steps
        self.demo_stop_on_success = bool(demo_stop_on_success)
        self.demo_show_goal = bool(demo_show_goal)
        self.trial_show_goal = bool(trial_show_goal)
        self.demo_retries = int(demo_retries)
        self.time_feature = time_feature
        self.use_prev_action = bool(prev_action)
        self.encoder = encoder
        if mode == "language" and encoder is None:
            from taskrl.tasks.metaworld.encoders import DEFAULT_WORD_ENCODER, make_word_encoder

            name = word_encoder or encoder_name or DEFAULT_WORD_ENCODER
            path_key = "model_dir" if name == "minilm" else "path"
            options = {path_key: word_encoder_path} if word_encoder_path and name != "hash" else {}
            self.encoder = make_word_encoder(name, **options)
        self.word_dim = int(self.encoder.dim) if mode == "language" else 0

        # observation layout
        sizes = [("env", ENV_OBS_DIM), ("instruction", self.word_dim), ("phase", 1), ("time", 1),
                 ("prev_reward" if mode == "rewards" else "success", 1)]
        if self.use_prev_action:
            sizes.append(("prev_action", ACTION_DIM))
        self.obs_slices: dict[str, slice] = {}
        offset = 0
        for key, size in sizes:
            if size:
                self.obs_slices[key] = slice(offset, offset + size)
                offset += size
        self.obs_dim = offset
        low = np.full(offset, -np.inf, np.float32)
        high = np.full(offset, np.inf, np.float32)
        for key in ("phase", "time", "success"):
            if key in self.obs_slices:
                low[self.obs_slices[key]], high[self.obs_slices[key]] = 0.0, 1.0
        if self.use_prev_action:
            low[self.obs_slices["prev_action"]], high[self.obs_slices["prev_action"]] = -1.0, 1.0
        self.observation_space = spaces.Box(low, high, dtype=np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, (ACTION_DIM,), dtype=np.float32)

        self.num_tasks = self.bench.num_tasks
        self.task_names = self.bench.task_names
        self.demo_failures: dict[str, int] = {}
        self.skipped_tasks: set[str] = set()
        self._demo_cache: dict[tuple[str, int], Demo] = {}
        self._warned: set[str] = set()
        self._task_name: str | None = None
        self._task_index = 0
        self._clear_episode()
        if seed is not None:
            super().reset(seed=seed)

    # ------------------------------------------------------------------ properties
    def task_structure(self) -> TaskStructure:
        """Task ids over the whole benchmark (PopArt heads), trials, the train / test splits."""
        return TaskStructure(num_tasks=int(self.num_tasks), task_names=tuple(self.task_names),
                             trial_length=self.trial_length, n_trials=self.n_trials,
                             splits=("train", "test"))

    @property
    def task_id(self) -> int:
        """The current class's stable id (index in ``task_names``), for PopArt only."""
        if self._task_name is None:
            raise TaskRLError("call reset() before reading task_id")
        return self.bench.task_id(self._task_name)

    @property
    def task_name(self) -> str | None:
        return self._task_name

    @property
    def phase(self) -> str:
        return self._phase

    @property
    def goal(self) -> np.ndarray:
        """The current task's goal position ``(3,)`` (hidden from the trial observations; what
        :mod:`taskrl.analysis.goal_probe` decodes from the agent's memory)."""
        return self._goal.copy()

    @property
    def tcp_position(self) -> np.ndarray:
        """The trial env's TCP centre ``(3,)`` (between the fingers; Meta-World's reach success
        is its distance to the goal; the observation's first entries are the hand body's,
        offset from it). What :mod:`taskrl.analysis.goal_paths` records along a trial."""
        if self._task_name is None:
            raise TaskRLError("call reset() before reading tcp_position")
        return np.array(self._trial_env.tcp_center, np.float64)

    @property
    def trial_length(self) -> int:
        """Agent steps per trial: ``ceil(max_path_length / action_repeat)`` (250 in v3)."""
        env = self._trial_env if self._task_name is not None else self.bench.trial_env(
            self.classes[0]
        )
        return math.ceil(env.max_path_length / self.action_repeat)

    @property
    def _trial_env(self) -> Any:
        assert self._task_name is not None
        return self.bench.trial_env(self._task_name)

    @property
    def _task(self) -> Any:
        assert self._task_name is not None
        return self.bench.tasks[self._split_key][self._task_name][self._task_index]

    @property
    def _played_task(self) -> Any:
        """The task the trials play: :attr:`_task`, goal-observable with ``trial_show_goal``."""
        return goal_observable_task(self._task) if self.trial_show_goal else self._task

    @property
    def _split_key(self) -> str:
        """The split whose goals the current class plays (:meth:`_split_of`)."""
        assert self._task_name is not None
        return self._split_of(self._task_name)

    def _split_of(self, name: str) -> str:
        """The split whose goals class ``name`` plays in this env: this env's own split when
        the class is in it (ML1's one class is in both, with different goals), else the
        class's. The demonstrations and the trials both take their goal from it."""
        if name in self.bench.classes[self.split]:
            return self.split
        return "train" if name in self.bench.classes["train"] else "test"

    # MuJoCo state of the current trial env, for taskrl.rollout.env_state
    @property
    def model(self) -> Any:
        if self._task_name is None:
            raise AttributeError("model")
        return self._trial_env.model

    @property
    def data(self) -> Any:
        if self._task_name is None:
            raise AttributeError("data")
        return self._trial_env.data

    # ------------------------------------------------------------------ episode logic
    def _clear_episode(self) -> None:
        self._phase = "trial"
        self._items = np.zeros((0, 0), np.float32)
        self._item_pos = 0
        self._trials_done = 0
        self._trial_step = 0
        self._trial_success = False
        self._steps_to_success: int | None = None
        self._successes: list[bool] = []
        self._steps_list: list[int] = []
        self._prev_action = np.zeros(ACTION_DIM, np.float32)
        self._prev_reward = 0.0
        self._env_obs = np.zeros(ENV_OBS_DIM, np.float32)
        self._goal = np.zeros(3, np.float64)

    def _demo(self, name: str, index: int) -> Demo:
        key = (name, index)
        demo = self._demo_cache.get(key)
        if demo is None:
            # the trial's own goal: on ML1 the class is in both splits with different goals,
            # so the split is this env's (_split_of), not the first that holds the class
            demo = run_demo(
                self.bench.demo_env(name),
                self.bench.tasks[self._split_of(name)][name][index],
                scripted_policy(name),
                every=self.demo_every,
                max_steps=self.demo_max_steps,
                stop_on_success=self.demo_stop_on_success,
                show_goal=self.demo_show_goal,
            )
            self._demo_cache[key] = demo
        return demo

    def _sample_task(self, options: dict[str, Any]) -> int:
        """Pick class + goal; in demo mode reject failed demonstrations. Returns rejections."""
        rng = self.np_random
        forced_name = options.get("task_name")
        forced_index = options.get("task_index")
        # evaluation: a forced goal whose demonstration fails gives way to the next goal
        next_goal = bool(options.get("next_goal_if_demo_fails")) and forced_index is not None
        rejected = 0
        while True:
            candidates = [c for c in self.classes if c not in self.skipped_tasks]
            if forced_name is not None:
                candidates = [forced_name]
            if not candidates:
                raise TaskRLError(
                    f"every task's scripted policy failed {self.demo_retries + 1} times: "
                    f"{sorted(self.skipped_tasks)}"
                )
            name = candidates[int(rng.integers(len(candidates)))]
            n_goals = len(self.bench.tasks[self._split_of(name)][name])
            for attempt in range(n_goals if next_goal else self.demo_retries + 1):
                index = (
                    (int(forced_index) + attempt) % n_goals if forced_index is not None
                    else int(rng.integers(n_goals))
                )
                if self.mode != "demo" or self._demo(name, index).success:
                    self._task_name, self._task_index = name, index
                    return rejected
                rejected += 1
                self.demo_failures[name] = self.demo_failures.get(name, 0) + 1
                if name not in self._warned:
                    self._warned.add(name)
                    warnings.warn(
                        f"scripted policy failed on {name} goal {index}; drawing another goal",
                        RuntimeWarning,
                        stacklevel=3,
                    )
                if forced_index is not None and not next_goal:
                    break
            if next_goal:
                raise TaskRLError(f"no goal of {name} has a successful demonstration")
            if forced_name is not None or forced_index is not None:
                raise TaskRLError(
                    f"the scripted demonstrations of {name} fail (goal {forced_index})"
                )
            self.skipped_tasks.add(name)
            warnings.warn(
                f"skipping {name}: its scripted policy failed {self.demo_retries + 1} times",
                RuntimeWarning,
                stacklevel=3,
            )

    def _start_instruction(self) -> None:
        self._phase = "instruction"
        self._item_pos = 0
        if self.mode == "demo":
            self._items = self._demo(self._task_name, self._task_index).frames  # type: ignore[arg-type]
        else:
            from taskrl.tasks.metaworld.language import encode_instruction, instruction_words

            words = instruction_words(self._task_name, self.np_random)  # type: ignore[arg-type]
            self._items = np.asarray(
                encode_instruction(words, self._goal, self.encoder), np.float32
            )

    def _start_trial(self) -> None:
        self._phase = "trial"
        self._trial_step = 0
        self._trial_success = False
        self._steps_to_success = None
        self._prev_action = np.zeros(ACTION_DIM, np.float32)
        obs, _ = self._trial_env.reset()
        self._env_obs = np.asarray(obs, np.float32)

    def _next_phase_after_trial(self, success: bool) -> None:
        if self.mode == "rewards" or success:
            self._start_trial()
        else:
            self._start_instruction()

    def _observation(self) -> np.ndarray:
        out = np.zeros(self.obs_dim, np.float32)
        s = self.obs_slices
        if self._phase == "instruction":
            out[s["phase"]] = 1.0
            row = self._items[self._item_pos]
            out[s["env" if self.mode == "demo" else "instruction"]] = row
            return out
        out[s["env"]] = self._env_obs
        T = self.trial_length
        if self.time_feature == "trial":
            out[s["time"]] = self._trial_step / T
        else:
            out[s["time"]] = (self._trials_done * T + self._trial_step) / (self.n_trials * T)
        if self.mode == "rewards":
            out[s["prev_reward"]] = self._prev_reward
        else:
            out[s["success"]] = float(self._trial_success)
        if self.use_prev_action:
            out[s["prev_action"]] = self._prev_action
        return out

    def _info(self) -> dict[str, Any]:
        return {
            "task_id": self.task_id,
            "task_name": self._task_name,
            "phase": self._phase,
            "trial_index": self._trials_done,
        }

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Sample a task and start its first instruction phase (or trial in rewards mode).

        ``options`` may force ``task_name`` (a class of this env) and ``task_index`` (its
        goal, 0–49), e.g. to evaluate every test task in turn; with
        ``next_goal_if_demo_fails`` a forced goal whose scripted demonstration fails gives way
        to the next goal (mod 50) that succeeds (the evaluation protocol,
        :func:`~taskrl.tasks.metaworld.evaluation.eval_reset_options`).
        """
        super().reset(seed=seed)
        options = dict(options or {})
        if options.get("task_name") is not None and options["task_name"] not in self.classes:
            raise TaskRLError(f"{options['task_name']!r} is not one of this env's tasks")
        self._clear_episode()
        rejected = self._sample_task(options)
        env = self._trial_env
        env.set_task(self._played_task)
        env.reset()
        self._goal = np.array(env._get_pos_goal(), np.float64)
        if self.mode == "rewards":
            self._start_trial()
        else:
            self._start_instruction()
        info = self._info()
        info["demo_retries"] = rejected
        return self._observation(), info

    def step(
        self, action: np.ndarray
    ) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        if self._task_name is None:
            raise TaskRLError("call reset() before step()")
        if self._trials_done >= self.n_trials:
            raise TaskRLError("the episode has ended; call reset()")
        if self._phase == "instruction":
            # §4.2: actions ignored, reward 0; one shown item per step
            self._item_pos += 1
            if self._item_pos >= len(self._items):
                self._start_trial()
            info = self._info()
            info["success"] = False
            return self._observation(), 0.0, False, False, info

        a = np.clip(np.asarray(action, np.float32).reshape(ACTION_DIM), -1.0, 1.0)
        env = self._trial_env
        reward, success, truncated = 0.0, False, False
        obs = None
        for _ in range(self.action_repeat):
            obs, r, _, truncated, inner = env.step(a)
            reward += float(r)
            success = success or bool(inner["success"])
            if truncated:
                break
        self._trial_step += 1
        self._env_obs = np.asarray(obs, np.float32)
        self._prev_action = a
        self._prev_reward = reward
        if success and not self._trial_success:
            self._trial_success = True
            self._steps_to_success = self._trial_step
        terminated = False
        end_info: dict[str, Any] = {}
        if truncated:
            finished = self._trials_done
            steps = self._steps_to_success if self._trial_success else self.trial_length
            self._successes.append(self._trial_success)
            self._steps_list.append(int(steps))  # type: ignore[arg-type]
            self._trials_done += 1
            end_info = {
                "trial_end": True,
                "finished_trial": finished,
                "trial_success": self._trial_success,
                "trial_steps_to_success": int(steps),  # type: ignore[arg-type]
            }
            if self._trials_done >= self.n_trials:
                terminated = True
                end_info["episode_successes"] = np.array(self._successes, bool)
                end_info["episode_steps_to_success"] = np.array(self._steps_list, np.int64)
            else:
                self._next_phase_after_trial(self._trial_success)
        info = self._info()
        info["success"] = success
        info.update(end_info)
        return self._observation(), reward, terminated, False, info

    # ------------------------------------------------------------------ save / restore
    def get_extra_state(self) -> dict[str, Any]:
        """JSON-able bookkeeping for :func:`taskrl.rollout.env_state.get_env_state`."""
        if self._task_name is None:
            return {"task_name": None}
        env = self._trial_env
        step_state: dict[str, Any] = {}
        for key, value in vars(env).items():
            if isinstance(value, (bool, int, float, np.bool_, np.integer, np.floating)):
                step_state[key] = value.item() if isinstance(value, np.generic) else value
        arrays = {
            k: np.asarray(getattr(env, k), np.float64).tolist()
            for k in _STEP_STATE_ARRAYS
            if getattr(env, k, None) is not None
        }
        return {
            "task_name": self._task_name,
            "task_index": self._task_index,
            "phase": self._phase,
            "items": self._items.tolist(),
            "item_dim": int(self._items.shape[1]) if self._items.ndim == 2 else 0,
            "item_pos": self._item_pos,
            "trials_done": self._trials_done,
            "trial_step": self._trial_step,
            "trial_success": self._trial_success,
            "steps_to_success": self._steps_to_success,
            "successes": list(self._successes),
            "steps_list": list(self._steps_list),
            "prev_action": self._prev_action.tolist(),
            "prev_reward": self._prev_reward,
            "env_obs": self._env_obs.tolist(),
            "goal": self._goal.tolist(),
            "demo_failures": dict(self.demo_failures),
            "skipped_tasks": sorted(self.skipped_tasks),
            "inner_scalars": step_state,
            "inner_arrays": arrays,
        }

    def set_extra_state(self, state: dict[str, Any]) -> None:
        """Inverse of :meth:`get_extra_state`; the MuJoCo state is restored after this."""
        if state.get("task_name") is None:
            self._task_name = None
            self._clear_episode()
            return
        self._task_name = state["task_name"]
        self._task_index = int(state["task_index"])
        env = self._trial_env
        env.set_task(self._played_task)
        env.reset()
        self._phase = state["phase"]
        dim = int(state["item_dim"])  # 0 in rewards mode (no instruction items)
        self._items = (np.asarray(state["items"], np.float32).reshape(-1, dim) if dim
                       else np.zeros((0, 0), np.float32))
        self._item_pos = int(state["item_pos"])
        self._trials_done = int(state["trials_done"])
        self._trial_step = int(state["trial_step"])
        self._trial_success = bool(state["trial_success"])
        self._steps_to_success = state["steps_to_success"]
        self._successes = [bool(x) for x in state["successes"]]
        self._steps_list = [int(x) for x in state["steps_list"]]
        self._prev_action = np.asarray(state["prev_action"], np.float32)
        self._prev_reward = float(state["prev_reward"])
        self._env_obs = np.asarray(state["env_obs"], np.float32)
        self._goal = np.asarray(state["goal"], np.float64)
        self.demo_failures = dict(state["demo_failures"])
        self.skipped_tasks = set(state["skipped_tasks"])
        for key, value in state["inner_scalars"].items():
            setattr(env, key, type(getattr(env, key))(value))
        for key, value in state["inner_arrays"].items():
            setattr(env, key, np.asarray(value, np.float64))

    def close(self) -> None:
        if self._owns_bench:  # a shared benchmark's envs may still be in use elsewhere
            self.bench.close()
        super().close()

