"""V-MPO training loop with a FIFO segment replay (thesis 003, Algorithm 2; Algorithm 1 at
replay ratio 1).

Sampler: ``n_envs`` environments stepped by a
:class:`~taskrl.rollout.sampler.SharedMemorySampler` (in this process, or by
``sampler_workers`` worker processes: the same trajectories either way) with one batched action
selection per step, acting with π_old and the core's cached state. Every loop collects one segment of
``segment_length`` transitions per env (plus the state after it, for bootstrapping) and stores
it with the core state at its start; then as many learner batches are drawn as keep
sampled / added at ``replay_ratio``.

**Time limits**: a step cut by the env's time limit (``truncated``, not ``terminated``) is
stored with reward r + γ·V(final_obs), the de-normalised value of the episode's last
observation given the core state after acting
(:meth:`~taskrl.agents.vmpo.agent.VMPOAgent.bootstrap_value`, online params), and still ends
the episode; a true termination stores r (no bootstrap). Meta-World instruction episodes end by
termination after their last trial.

**Multi-task instruction episodes** (thesis 003 §4.2, §5.2; envs whose
:func:`~taskrl.tasks.base.task_structure` declares task splits, i.e.
:class:`~taskrl.tasks.metaworld.instruction.InstructionEpisodeEnv`):

* PopArt keeps one head per ``num_tasks`` (15 for ML10, 50 for ML45); each stored step
  carries the task id of its observation (``info["task_id"]``; after an auto-reset, the new
  episode's), so the learner normalises per task (§2.4). ``popart=False`` (thesis 003 Fig 5.5) uses one
  shared output with frozen statistics μ = 0, σ = 1 — exactly V-MPO without normalisation —
  and feeds task id 0 to the learner while the replay keeps the true ids.
* Bootstrapping is cut only where the *episode* ends (after ``n_trials`` trials). A trial end
  is a time limit of the task MDP inside one episode, and the episode's return is what the
  agent maximises across trials (thesis 003 Figure 4.1; §5.2.2 argues that with γ = 0.99 the value of a
  trial is only "relatively independent" of the next trial's rewards, i.e. they do flow in),
  so n-step returns run across trial ends and instruction phases.
* Training metrics of the episodes finished in a loop: ``trial_success`` (average trial
  success) and ``trial_success/trial_<i>`` per trial index.
* :meth:`VMPOTrainer.evaluate` plays ``eval_episodes`` episodes per split (train, and test
  with ``eval_test_split``) in lockstep with the online policy π (stochastic unless
  ``eval_deterministic``; its RNG is seeded from the env step, so evaluation neither touches
  the training RNG nor changes on resume) and reports ``eval_return`` plus
  :func:`~taskrl.tasks.metaworld.evaluation.summarize`'s ``train/...`` and ``test/...``
  metrics (success, per trial index, steps until success per trial index, per task).
"""

from __future__ import annotations

import threading
from typing import Any

import gymnasium as gym
import jax
import numpy as np

from taskrl.agents.vmpo.agent import VMPOAgent, state_batch_axis
from taskrl.agents.vmpo.hyperparams import VMPOHyperparams
from taskrl.agents.vmpo.networks import MIN_STD, VMPONetwork, softplus_inverse
from taskrl.checkpoint import (
    AGENT_PREFIX,
    arrays_to_leaves,
    leaves_to_arrays,
    prefixed,
    unprefixed,
)
from taskrl.config import VMPOConfig, section
from taskrl.data.segment_replay import SegmentReplay
from taskrl.errors import TaskRLError
from taskrl.rollout.episodes import EVAL_SEED, EpisodePolicy, run_episodes
from taskrl.rollout.sampler import SharedMemorySampler
from taskrl.rollout.vector import StepResult
from taskrl.tasks.base import task_structure
from taskrl.tasks.discrete import discrete_actions
from taskrl.tasks.registry import make_env, with_env_option
from taskrl.trainers.base import policy_rng, refuse_task

__all__ = ["EVAL_SEED", "VMPOTrainer"]


def _core_kwargs(cfg: VMPOConfig) -> tuple[tuple[str, Any], ...]:
    ln = ("input_layer_norm", cfg.input_layer_norm)
    if cfg.core == "gtrxl":
        return (("num_layers", cfg.core_layers), ("d_model", cfg.d_model),
                ("num_heads", cfg.num_heads), ("memory_len", cfg.memory_len), ln)
    if cfg.core == "gru":
        return (("d_model", cfg.d_model), ln)
    return (("d_model", cfg.d_model), ("num_layers", cfg.core_layers), ln)


class VMPOTrainer:
    def __init__(self, config: VMPOConfig) -> None:
        self.config = cfg = config
        probe = make_env(cfg.env)
        self.structure = task_structure(probe)
        # Envs with task splits (Meta-World instruction episodes) train on the first split
        # and are evaluated per split; the others get one eval env (the probe).
        self.instruction = bool(self.structure.splits)
        self.eval_env = None if self.instruction else probe
        self._eval_envs: dict[str, list[gym.Env]] = {}
        self.num_tasks = self.structure.num_tasks
        space = probe.action_space
        if not isinstance(space, gym.spaces.Box):
            raise TaskRLError(f"V-MPO here needs a Box or Discrete action space, {cfg.env} has "
                              f"{space}")
        n_actions = discrete_actions(space)  # a categorical policy (DiscreteBox of make_env)
        self.act_low, self.act_high = space.low, space.high
        obs_dim = probe.observation_space.shape[0]
        act_dim = space.shape[0]
        head_tasks = self.num_tasks if cfg.popart else 1
        offset = 0.0 if cfg.init_std is None else softplus_inverse(cfg.init_std - MIN_STD)
        net = VMPONetwork(act_dim, cfg.core, _core_kwargs(cfg), num_tasks=head_tasks,
                          tanh_mean=cfg.tanh_mean, std_offset=offset,
                          state_dependent_std=cfg.state_dependent_std,
                          separate_value_torso=cfg.separate_value_torso, n_actions=n_actions)
        self.agent = VMPOAgent(obs_dim, act_dim, net, section(cfg, VMPOHyperparams), seed=cfg.seed)
        self.rng = np.random.default_rng(cfg.seed)
        core_state = self.agent.initial_core_state(cfg.n_envs)
        self._axes = state_batch_axis(core_state)
        leaves = jax.tree_util.tree_leaves(core_state)
        axes = jax.tree_util.tree_leaves(self._axes)
        seg_fields = {f"core/{i}": (np.moveaxis(np.asarray(x), a, 0).shape[1:], np.asarray(x).dtype)
                      for i, (x, a) in enumerate(zip(leaves, axes, strict=True))}
        T1 = cfg.segment_length + 1
        self.replay = SegmentReplay(
            {"obs": ((obs_dim,), np.float32), "actions": ((act_dim,), np.float32),
             "rewards": ((), np.float32), "dones": ((), np.float32), "resets": ((), bool),
             "task_ids": ((), np.int32)},
            segment_length=T1, batch_size=cfg.batch_size, t_target=cfg.t_target,
            replay_ratio=cfg.replay_ratio, segment_fields=seg_fields,
        )
        self.core_state = core_state
        # Env i starts from seed `seed * 10_000 + i` whatever the worker count.
        self.sampler = SharedMemorySampler(self._train_env_names(), cfg.n_envs,
                                           n_workers=cfg.sampler_workers, seed=cfg.seed * 10_000)
        self.obs = self.sampler.reset()
        self.task_ids = self.sampler.task_ids
        self.reset_flags = np.ones(cfg.n_envs, bool)
        self._truncations: list[tuple[int, StepResult, Any, np.ndarray]] = []
        self.env_steps = 0
        self.loops = 0
        self.learner_steps = 0

    def _train_env_names(self) -> list[str]:
        """Env name per sampler env: the first task split (``split=train``) where the env has
        splits; with ``bind_tasks`` env i bound to train class i mod C (Meta-World)."""
        cfg = self.config
        if not self.instruction:
            return [cfg.env] * cfg.n_envs
        name = with_env_option(cfg.env, "split", self.structure.splits[0])
        if cfg.bind_tasks:
            from taskrl.tasks.metaworld.evaluation import bound_env_names

            return bound_env_names(name, cfg.n_envs)
        return [name] * cfg.n_envs

    @property
    def envs(self) -> list[gym.Env]:
        """The training envs when they live in this process (``sampler_workers=0``), else []."""
        return self.sampler.envs

    def close(self) -> None:
        """Stop the sampler's worker processes (idempotent)."""
        self.sampler.close()

    # ---- core state <-> batch-first numpy ---------------------------------------------
    def _state_to_numpy(self, state: Any) -> list[np.ndarray]:
        return [np.moveaxis(np.asarray(x), a, 0) for x, a in
                zip(jax.tree_util.tree_leaves(state), jax.tree_util.tree_leaves(self._axes), strict=True)]

    def _state_from_numpy(self, arrays: list[np.ndarray]) -> Any:
        treedef = jax.tree_util.tree_structure(self._axes)
        axes = jax.tree_util.tree_leaves(self._axes)
        return jax.tree_util.tree_unflatten(
            treedef, [np.moveaxis(x, 0, a) for x, a in zip(arrays, axes, strict=True)])

    # ---- the loop ----------------------------------------------------------------------
    def _collect_segment(
        self, behaviour: Any, records: list[Any] | None = None, bootstrap: bool = True,
    ) -> tuple[dict[str, np.ndarray], list[float]]:
        """One segment per env acting with ``behaviour`` params (π_old) and the cached core state.

        Fields ``(N, n + 1, ...)``; ``task_ids`` is the task of each stored observation.
        Finished instruction episodes are appended to ``records``. Time-limit truncations are
        bootstrapped (module doc) at the end unless ``bootstrap=False``: then
        :meth:`_bootstrap_truncations` must be called before the segment is stored."""
        cfg = self.config
        n, N = cfg.segment_length, cfg.n_envs
        seg = {k: [] for k in ("obs", "actions", "rewards", "dones", "resets", "task_ids")}
        start_state = self._state_to_numpy(self.core_state)
        finished: list[float] = []
        records = [] if records is None else records
        self._truncations = []
        for t in range(n):
            actions, self.core_state = self.agent.act(self.obs, self.core_state, self.reset_flags,
                                                      self.rng, params=behaviour)
            seg["obs"].append(self.obs.copy())
            seg["resets"].append(self.reset_flags.copy())
            seg["task_ids"].append(self.task_ids.copy())
            seg["actions"].append(actions)
            res = self.sampler.step(actions, self.act_low, self.act_high)
            finished.extend(res.finished)
            records.extend(res.records.values())
            if res.truncated.any():  # V(final_obs) given the core state after this act
                self._truncations.append((t, res, self.core_state, self.task_ids))
            dones = res.dones
            self.reset_flags = dones.astype(bool)
            self.obs, self.task_ids = res.obs, res.task_ids
            seg["rewards"].append(res.rewards)
            seg["dones"].append(dones)
        # The state after the last transition, for the bootstrap value (dummy action/reward).
        seg["obs"].append(self.obs.copy())
        seg["resets"].append(self.reset_flags.copy())
        seg["task_ids"].append(self.task_ids.copy())
        seg["actions"].append(np.zeros_like(seg["actions"][0]))
        seg["rewards"].append(np.zeros(N, np.float32))
        seg["dones"].append(np.zeros(N, np.float32))
        out = {k: np.stack(v, axis=1) for k, v in seg.items()}
        out["task_ids"] = out["task_ids"].astype(np.int32)
        out.update({f"core/{i}": x for i, x in enumerate(start_state)})
        if bootstrap:
            self._bootstrap_truncations(out)
        return out, finished

    def _bootstrap_truncations(self, segment: dict[str, np.ndarray]) -> None:
        """Add γ·V(final_obs) to the stored reward of every time-limit truncation of the segment
        just collected (not to terminations), with the online params of now (after the
        concurrent learner joined, so the result does not depend on thread timing)."""
        gamma = self.config.gamma
        for t, res, core_state, task_ids in self._truncations:
            value = self.agent.bootstrap_value(res.final_obs, core_state, task_ids)
            segment["rewards"][:, t] += np.where(res.truncated, gamma * value, 0.0).astype(
                np.float32)
        self._truncations = []

    def _draw_batches(self) -> list[tuple[dict[str, np.ndarray], Any]]:
        """Learner batches due now (thesis 003 Algorithm 2, line 7), each with its core start state."""
        cfg = self.config
        n_core = len(jax.tree_util.tree_leaves(self._axes))
        batches = []
        while len(self.replay) >= cfg.batch_size and self.replay.batches_due() > 0:
            batch = self.replay.sample(self.rng)
            if not cfg.popart:  # one shared value output: every step is "task" 0
                batch["task_ids"] = np.zeros_like(batch["task_ids"])
            core = self._state_from_numpy([batch.pop(f"core/{i}") for i in range(n_core)])
            batches.append((batch, core))
        return batches

    def _learn(self, batches: list[tuple[dict[str, np.ndarray], Any]], infos: list) -> None:
        for batch, core in batches:
            infos.append(self.agent.learn(batch, core))

    def loop_size(self) -> tuple[int, bool, str]:
        """Env steps per loop, whether exact, and why (:func:`taskrl.run.budget_note`)."""
        cfg = self.config
        return (cfg.n_envs * cfg.segment_length, True,
                f"n_envs {cfg.n_envs} × segment_length {cfg.segment_length}")

    def train_loop(self) -> dict[str, float]:
        """Collect one segment per env, store it, and take the learner steps that are due.

        With ``concurrent_learner`` the learner steps run in a second thread while the
        sampler collects (appendix A runs them in parallel too). To stay deterministic, the
        batches are drawn before collection (so they never contain this loop's segments) and
        the sampler acts with a snapshot of π_old taken at the start of the loop.
        """
        cfg = self.config
        infos: list[dict[str, float]] = []
        records: list[Any] = []
        if cfg.concurrent_learner:
            batches = self._draw_batches()
            behaviour = self.agent.state.target_params
            learner = threading.Thread(target=self._learn, args=(batches, infos))
            learner.start()
            segment, finished = self._collect_segment(behaviour, records, bootstrap=False)
            learner.join()
            self._bootstrap_truncations(segment)
            self.replay.add(segment)
            self.agent.observe(segment["obs"][:, :-1])
        else:
            segment, finished = self._collect_segment(self.agent.state.target_params, records)
            self.replay.add(segment)
            self.agent.observe(segment["obs"][:, :-1])
            batches = self._draw_batches()
            self._learn(batches, infos)
        self.learner_steps += len(batches)
        self.env_steps += cfg.n_envs * cfg.segment_length
        self.loops += 1
        metrics: dict[str, float] = {}
        if finished:
            metrics["train_return"] = float(np.mean(finished))
        if records:  # average trial success of the episodes finished in this loop (§5.2)
            successes = np.array([r.successes for r in records], np.float64)
            metrics["trial_success"] = float(successes.mean())
            metrics["episodes"] = float(len(records))
            for i, s in enumerate(successes.mean(axis=0)):
                metrics[f"trial_success/trial_{i}"] = float(s)
        if infos:
            metrics.update({k: float(np.mean([i[k] for i in infos])) for k in infos[0]})
        metrics["learner_steps"] = float(self.learner_steps)
        metrics["replay_ratio"] = self.replay.replay_ratio
        return metrics

    def acting_policy(self, deterministic: bool = True, rng: np.random.Generator | None = None,
                      task: Any = None) -> EpisodePolicy:
        """The online policy π (:meth:`taskrl.trainers.base.Trainer.acting_policy`; for
        :func:`~taskrl.rollout.episodes.run_episodes`): batched, with the cached core state,
        cleared where an episode starts. Instruction episodes carry their task in the
        observation, so no ``task`` is taken."""
        refuse_task(task, "V-MPO")
        gen = None if deterministic else policy_rng(rng)
        state: dict[str, Any] = {}

        def policy(obs: np.ndarray, first: np.ndarray) -> np.ndarray:
            if first.all() or state.get("n") != len(obs):
                state["core"], state["n"] = self.agent.initial_core_state(len(obs)), len(obs)
            a, state["core"] = self.agent.act(obs, state["core"], first, gen,
                                              deterministic=deterministic, behaviour=False)
            return a

        return policy

    def evaluate(self) -> dict[str, Any]:
        """Undiscounted return of the online policy's mean, ``eval_episodes`` fixed seeds;
        on instruction envs see :meth:`evaluate_instruction`."""
        if self.instruction:
            return self.evaluate_instruction()
        assert self.eval_env is not None
        n = self.config.eval_episodes
        ep = run_episodes([self.eval_env], self.acting_policy(), n_episodes=n,
                          seeds=range(EVAL_SEED, EVAL_SEED + n))
        returns = ep.returns.tolist()
        return {"eval_return": float(np.mean(returns)), "eval_returns": returns}

    # ---- Meta-World evaluation (thesis 003 §5.2: trial success on train and test tasks) ---
    def eval_envs(self, split: str) -> list[gym.Env]:
        """``eval_episodes`` instruction envs of ``split`` (built once, then reused)."""
        if split not in self._eval_envs:
            name = with_env_option(self.config.env, "split", split)
            self._eval_envs[split] = [make_env(name) for _ in range(self.config.eval_episodes)]
        return self._eval_envs[split]

    def play_instruction_episodes(self, envs: list[gym.Env], rng: np.random.Generator | None,
                                  deterministic: bool) -> tuple[list[Any], list[float]]:
        """One episode per env in lockstep with the online policy (batched, cached memory), on
        the fixed evaluation set (:func:`~taskrl.tasks.metaworld.evaluation.eval_reset_options`).

        Returns the :class:`EpisodeRecord` and the undiscounted return of each episode."""
        from taskrl.tasks.metaworld.evaluation import eval_reset_options

        k = len(envs)
        ep = run_episodes(envs, self.acting_policy(deterministic, rng),
                          seeds=range(EVAL_SEED, EVAL_SEED + k),
                          options=eval_reset_options(envs[0], k))
        return ep.records, ep.returns.tolist()

    def evaluate_instruction(self) -> dict[str, Any]:
        """Trial success on the train (and test) classes (thesis 003 Figures 5.3-5.6).

        ``eval_return`` is the mean episode return on the train split (the run's curve); the
        row also holds :func:`~taskrl.tasks.metaworld.evaluation.summarize`'s metrics with
        prefixes ``train/`` and ``test/`` and the per-episode returns."""
        from taskrl.tasks.metaworld.evaluation import summarize

        cfg = self.config
        rng = None if cfg.eval_deterministic else np.random.default_rng(
            [cfg.seed, self.env_steps, 7])
        out: dict[str, Any] = {}
        splits = self.structure.splits if cfg.eval_test_split else self.structure.splits[:1]
        for split in splits:
            records, returns = self.play_instruction_episodes(
                self.eval_envs(split), rng, cfg.eval_deterministic)
            out.update(summarize(records, prefix=f"{split}/"))
            out[f"{split}/return"] = float(np.mean(returns))
            out[f"{split}/returns"] = returns
        first = self.structure.splits[0]
        out["eval_return"] = out[f"{first}/return"]
        out["eval_returns"] = out[f"{first}/returns"]  # what `taskrl eval` reads
        return out

    # ---- checkpoints: agent, replay, sampler (env states mid-episode, core state) -----
    def state_arrays(self) -> dict[str, np.ndarray]:
        out = leaves_to_arrays(self.agent.state_leaves())
        out.update(prefixed("replay", self.replay.state_dict()))
        out.update({f"core/{i}": x for i, x in enumerate(self._state_to_numpy(self.core_state))})
        out.update(self.sampler.state_arrays(self.obs))
        out["sampler/reset_flags"] = self.reset_flags
        return out

    def state_meta(self) -> dict[str, Any]:
        return {"env_steps": self.env_steps, "loops": self.loops,
                "learner_steps": self.learner_steps, "rng": self.rng.bit_generator.state,
                "envs": self.sampler.state_meta()}

    def upgrade_checkpoint_arrays(self, arrays: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """A GTrXL checkpoint of the other parameter layout (per-layer ``layer_0`` ... or the
        scanned ``layers``, :attr:`~taskrl.nets.gtrxl.GTrXL.scan_layers`) in this trainer's
        (:func:`~taskrl.nets.gtrxl.stack_layer_params` / ``unstack_layer_params``); any other
        checkpoint unchanged."""
        from taskrl.agents.state import state_from_leaves, state_to_leaves
        from taskrl.nets.gtrxl import has_scanned_layers, stack_layer_params, unstack_layer_params

        leaves = arrays_to_leaves(arrays)
        if self.config.core != "gtrxl" or len(leaves) == len(self.agent.state_leaves()):
            return arrays
        layers = self.config.core_layers
        scanned = has_scanned_layers(self.agent.state.params)
        to_other, back = ((unstack_layer_params, stack_layer_params) if scanned
                          else (stack_layer_params, unstack_layer_params))
        try:
            old = state_from_leaves(to_other(self.agent.state, layers), leaves)
        except ValueError:
            return arrays  # another config: verify_checkpoint says what does not fit
        upgraded = leaves_to_arrays(state_to_leaves(back(old, layers)))
        return {**{k: v for k, v in arrays.items() if not k.startswith(AGENT_PREFIX + "/")},
                **upgraded}

    def load_state(self, arrays: dict[str, np.ndarray], meta: dict[str, Any]) -> None:
        self.agent.load_state_leaves(arrays_to_leaves(arrays))
        self.replay.load_state_dict(unprefixed(arrays, "replay"))
        self.env_steps, self.loops = int(meta["env_steps"]), int(meta["loops"])
        self.learner_steps = int(meta["learner_steps"])
        self.rng.bit_generator.state = meta["rng"]
        n_core = len(jax.tree_util.tree_leaves(self._axes))
        self.core_state = self._state_from_numpy([arrays[f"core/{i}"] for i in range(n_core)])
        self.obs = self.sampler.load_state(arrays, meta["envs"])
        self.reset_flags = arrays["sampler/reset_flags"].copy()
        self.task_ids = self.sampler.task_ids
