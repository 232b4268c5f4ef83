"""HIRO training loop (Nachum et al. 2018; thesis 001 §2.6 compares HiPPO with it, Fig 2.5, and
shows it needs the ground-truth (x, y), Fig 2.7).

Two agents of the library's off-policy interface (:func:`taskrl.agents.offpolicy.
make_offpolicy_agent`, ``agent=td3`` as in HIRO, or ``sac``), both with an empty task vector:

* the higher level sees the observation and every ``high_period`` = c steps (and at each
  episode start) outputs a goal g ∈ [−1, 1]^G, scaled by ``goal_scale``: a desired change of the
  goal-space coordinates — the ground-truth position appended by the env's ``com_obs=true``
  (``goal_space=com``, Fig 2.7 "with (x, y)") or the first ``goal_dim`` robot-observation
  entries (``goal_space=robot``: joint positions and orientation, no position: "without");
* the lower level sees [observation, g_t], is rewarded r_lo = −‖s_t + g_t − s_{t+1}‖ (times
  ``low_reward_scale``) and its goal moves by h: g_{t+1} = s_t + g_t − s_{t+1}
  (:mod:`taskrl.agents.hiro.correction`), which its next observation carries.

The higher level stores (s_t, g_t, ``high_reward_scale`` · Σ R, s_{t+c}) with the segment's
observations and low actions; at every high-level update each sampled transition's goal is
relabelled by HIRO's off-policy correction (``off_policy_correction``; 10 candidates) under the
current lower level. Each loop collects ``steps_per_loop`` steps of every env, then takes
``updates_per_loop`` lower-level and ``updates_per_loop / c`` higher-level gradient steps
(HIRO: the higher level trains every c steps); before ``warmup_steps`` env steps both levels
act uniformly at random and nothing trains. Everything random comes from the run's numpy
Generator and the agents' states; checkpoints hold both agents, both buffers, the envs
mid-episode and the segments in progress, so a resumed run continues exactly.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from taskrl.agents.hiro.correction import (
    RingBuffer,
    goal_candidates,
    goal_transition,
    segment_log_likelihood,
)
from taskrl.agents.offpolicy import make_offpolicy_agent
from taskrl.checkpoint import arrays_to_leaves, leaves_to_arrays
from taskrl.config import HIROConfig
from taskrl.errors import TaskRLError
from taskrl.rollout.episodes import EpisodePolicy, run_episodes
from taskrl.rollout.sampler import SharedMemorySampler
from taskrl.tasks.registry import make_env
from taskrl.trainers.base import SamplerTrainer, refuse_task
from taskrl.trainers.hippo import robot_obs_dim_of

_SEG_KEYS = ("seg_t", "goal", "seg_action", "seg_obs0", "seg_reward", "seg_obs", "seg_actions")


class HIROTrainer(SamplerTrainer):
    """HIRO behind the :class:`Trainer` protocol (module docstring)."""

    def __init__(self, config: HIROConfig) -> None:
        self.config = cfg = config
        self.eval_env = make_env(cfg.env)
        space = self.eval_env.action_space
        if not isinstance(space, gym.spaces.Box):
            raise TaskRLError(f"HIRO here needs a Box action space, {cfg.env} has {space}")
        self.act_low, self.act_high = space.low.astype(np.float64), space.high.astype(np.float64)
        self.obs_dim = d = int(np.prod(self.eval_env.observation_space.shape))
        self.act_dim = a = int(space.shape[0])
        self.goal_idx = self._goal_indices()
        G = len(self.goal_idx)
        c = cfg.high_period
        self.low = make_offpolicy_agent(cfg.agent, d + G, a, 0, cfg, seed=cfg.seed)
        self.high = make_offpolicy_agent(cfg.agent, d, G, 0, cfg, seed=cfg.seed + 1)
        self.agent = self.low  # the attribute other trainers expose (both levels share settings)
        self.rng = np.random.default_rng(cfg.seed)
        self.low_buffer = RingBuffer(cfg.replay_size, {
            "obs": (d + G,), "actions": (a,), "rewards": (), "next_obs": (d + G,),
            "terminated": ()})
        self.high_buffer = RingBuffer(max(1, cfg.replay_size // c), {
            "obs": (d,), "actions": (G,), "rewards": (), "next_obs": (d,), "terminated": (),
            "seg_obs": (c, d), "seg_actions": (c, a), "seg_len": ()})
        self.sampler = SharedMemorySampler(cfg.env, cfg.n_envs, n_workers=cfg.sampler_workers,
                                           seed=cfg.seed * 10_000)
        self.obs = self.sampler.reset()
        N = cfg.n_envs
        self.seg = {"seg_t": np.zeros(N, np.int64), "goal": np.zeros((N, G)),
                    "seg_action": np.zeros((N, G)), "seg_obs0": np.zeros((N, d)),
                    "seg_reward": np.zeros(N), "seg_obs": np.zeros((N, c, d)),
                    "seg_actions": np.zeros((N, c, a))}
        self.env_steps = 0
        self.loops = 0

    def _goal_indices(self) -> np.ndarray:
        cfg, d = self.config, self.obs_dim
        if cfg.goal_space == "com":
            return np.array([d - 2, d - 1])
        robot = robot_obs_dim_of(self.eval_env, 0) if hasattr(
            self.eval_env.unwrapped, "robot_obs_dim") else d
        n = cfg.goal_dim or robot
        if n > robot:
            raise TaskRLError(f"goal_dim={n} exceeds the env's {robot} robot observation entries")
        return np.arange(n)

    # ---- acting -----------------------------------------------------------------------
    def _to_env(self, a: np.ndarray) -> np.ndarray:
        """[−1, 1] actions → the env's action box."""
        return self.act_low + (np.clip(a, -1, 1) + 1.0) * 0.5 * (self.act_high - self.act_low)

    def _none(self, n: int) -> np.ndarray:
        return np.zeros((n, 0), np.float32)

    def _act(self, agent: Any, obs: np.ndarray, dim: int, explore: bool) -> np.ndarray:
        if self.env_steps < self.config.warmup_steps and explore:
            return self.rng.uniform(-1, 1, (len(obs), dim)).astype(np.float32)
        return np.asarray(agent.act(obs.astype(np.float32), self._none(len(obs)),
                                    self.rng if explore else None,
                                    deterministic=not explore), np.float32)

    def _step(self) -> list[float]:
        """One step of every env: new goals where due, lower-level actions, the transitions."""
        cfg, s = self.config, self.seg
        G, idx, scale = len(self.goal_idx), self.goal_idx, cfg.goal_scale
        N = cfg.n_envs
        due = s["seg_t"] == 0
        if due.any():
            a_h = self._act(self.high, self.obs[due], G, explore=True)
            s["seg_action"][due] = a_h
            s["goal"][due] = a_h * scale
            s["seg_obs0"][due] = self.obs[due]
            s["seg_reward"][due] = 0.0
        low_obs = np.concatenate([self.obs, s["goal"]], axis=1)
        a = self._act(self.low, low_obs, self.act_dim, explore=True)
        res = self.sampler.step(self._to_env(a), self.act_low, self.act_high)
        s_next = res.final_obs.astype(np.float64)
        rows = np.arange(N)
        t = s["seg_t"]
        s["seg_obs"][rows, t] = self.obs
        s["seg_actions"][rows, t] = a
        goal_next = goal_transition(self.obs[:, idx], s["goal"], s_next[:, idx])
        r_lo = -np.linalg.norm(goal_next, axis=1) * cfg.low_reward_scale
        self.low_buffer.add({"obs": low_obs, "actions": a, "rewards": r_lo,
                             "next_obs": np.concatenate([s_next, goal_next], axis=1),
                             "terminated": res.terminated.astype(np.float32)})
        s["seg_reward"] += res.rewards
        s["seg_t"] = t + 1
        done = (s["seg_t"] >= cfg.high_period) | (res.dones > 0)
        if done.any():
            self.high_buffer.add({
                "obs": s["seg_obs0"][done], "actions": s["seg_action"][done],
                "rewards": s["seg_reward"][done] * cfg.high_reward_scale,
                "next_obs": s_next[done], "terminated": res.terminated[done].astype(np.float32),
                "seg_obs": s["seg_obs"][done], "seg_actions": s["seg_actions"][done],
                "seg_len": s["seg_t"][done].astype(np.float32)})
        s["goal"] = goal_next
        s["seg_t"] = np.where(done, 0, s["seg_t"])
        self.obs = res.obs.astype(np.float32)
        return list(res.finished)

    # ---- learning ---------------------------------------------------------------------
    def relabel(self, batch: dict[str, np.ndarray]) -> tuple[np.ndarray, float]:
        """HIRO's off-policy correction of a high-level batch (flat ``(M, ...)``): the
        relabelled actions in [−1, 1] and the share of transitions whose goal changed."""
        cfg, idx, scale = self.config, self.goal_idx, self.config.goal_scale
        cands = goal_candidates(batch["actions"] * scale, batch["obs"][:, idx],
                                batch["next_obs"][:, idx], scale, cfg.n_candidates, self.rng)
        ll = segment_log_likelihood(
            cands, batch["seg_obs"][..., idx], batch["seg_obs"], batch["seg_actions"],
            batch["seg_len"],
            lambda x: self.low.act(x, self._none(len(x)), None, deterministic=True))
        best = np.argmax(ll, axis=1)
        return (cands[np.arange(len(best)), best] / scale).astype(np.float32), float(
            np.mean(best != 0))

    def _batches(self, buf: RingBuffer, n: int) -> dict[str, np.ndarray]:
        b = buf.sample(self.rng, (n, self.config.batch_size))
        b["tasks"] = np.zeros((n, self.config.batch_size, 0), np.float32)
        return b

    def loop_size(self) -> tuple[int, bool, str]:
        """Env steps per loop, whether exact, and why (:func:`taskrl.run.budget_note`)."""
        cfg = self.config
        return (cfg.steps_per_loop * cfg.n_envs, True,
                f"n_envs {cfg.n_envs} × steps_per_loop {cfg.steps_per_loop}")

    def train_loop(self) -> dict[str, float]:
        cfg = self.config
        finished: list[float] = []
        for _ in range(cfg.steps_per_loop):
            finished.extend(self._step())
        self.env_steps += cfg.steps_per_loop * cfg.n_envs
        self.loops += 1
        metrics: dict[str, float] = {}
        learn = self.env_steps >= cfg.warmup_steps and cfg.updates_per_loop > 0
        if learn:
            low = self._batches(self.low_buffer, cfg.updates_per_loop)
            metrics.update({f"low/{k}": v for k, v in self.low.update_many(low).items()})
        if learn and self.high_buffer.size > 0:  # (no segment may have ended yet)
            n_high = max(1, cfg.updates_per_loop // cfg.high_period)
            high = self._batches(self.high_buffer, n_high)
            if cfg.off_policy_correction:
                flat = {k: v.reshape(-1, *v.shape[2:]) for k, v in high.items() if k != "tasks"}
                actions, changed = self.relabel(flat)
                high["actions"] = actions.reshape(high["actions"].shape)
                metrics["high/relabelled_share"] = changed
            high = {k: high[k] for k in ("obs", "actions", "rewards", "next_obs",
                                         "terminated", "tasks")}
            metrics.update({f"high/{k}": v for k, v in self.high.update_many(high).items()})
        if finished:
            metrics["train_return"] = float(np.mean(finished))
        return metrics

    # ---- evaluation -------------------------------------------------------------------
    def evaluate_on(self, env: gym.Env, episodes: int, seed: int) -> list[float]:
        """Returns of ``episodes`` episodes of the deterministic hierarchy (a new goal every c
        steps, both levels' mean actions) on ``env``, reset with seeds ``seed, …``."""
        ep = run_episodes([env], self.acting_policy(), n_episodes=episodes,
                          seeds=range(seed, seed + episodes))
        return ep.returns.tolist()

    def acting_policy(self, deterministic: bool = True, rng: np.random.Generator | None = None,
                      task: Any = None) -> EpisodePolicy:
        """:meth:`taskrl.trainers.base.Trainer.acting_policy`: a new goal every c steps, moved
        by the goal transition h in between; deterministic: both levels' mean actions, else
        with their exploration noise (drawn from the trainer's own Generator; ``rng`` unused)."""
        refuse_task(task, "HIRO")
        cfg, idx, explore = self.config, self.goal_idx, not deterministic
        state: dict[str, Any] = {}

        def policy(obs: np.ndarray, first: np.ndarray) -> np.ndarray:
            obs = obs.astype(np.float32)
            if first.all() or len(state.get("prev", ())) != len(obs):
                state.clear()
                state["t"] = 0
            elif "prev" in state:  # the goal moves with h between decisions
                state["goal"] = goal_transition(state["prev"][:, idx], state["goal"],
                                                obs[:, idx])
            if state["t"] % cfg.high_period == 0:
                state["goal"] = self._act(self.high, obs, len(idx), explore=explore) * (
                    cfg.goal_scale)
            a = self._act(self.low, np.concatenate([obs, state["goal"]], axis=1),
                          self.act_dim, explore=explore)
            state["prev"] = obs
            state["t"] += 1
            return self._to_env(a)

        return policy

    # ---- checkpoints ------------------------------------------------------------------
    def state_arrays(self) -> dict[str, np.ndarray]:
        out = leaves_to_arrays(self.low.state_leaves(), prefix="hiro_low")
        out.update(leaves_to_arrays(self.high.state_leaves(), prefix="hiro_high"))
        out.update(self.low_buffer.state_arrays("hiro_low_buffer"))
        out.update(self.high_buffer.state_arrays("hiro_high_buffer"))
        out.update({f"hiro_segment/{k}": np.asarray(v) for k, v in self.seg.items()})
        out.update(self.sampler.state_arrays(self.obs))
        return out

    def state_meta(self) -> dict[str, Any]:
        return {"env_steps": self.env_steps, "loops": self.loops,
                "rng": self.rng.bit_generator.state, "envs": self.sampler.state_meta()}

    def load_state(self, arrays: dict[str, np.ndarray], meta: dict[str, Any]) -> None:
        self.low.load_state_leaves(arrays_to_leaves(arrays, prefix="hiro_low"))
        self.high.load_state_leaves(arrays_to_leaves(arrays, prefix="hiro_high"))
        self.low_buffer.load_state_arrays(arrays, "hiro_low_buffer")
        self.high_buffer.load_state_arrays(arrays, "hiro_high_buffer")
        self.seg = {k: arrays[f"hiro_segment/{k}"].copy() for k in _SEG_KEYS}
        self.obs = self.sampler.load_state(arrays, meta["envs"])
        self.env_steps, self.loops = int(meta["env_steps"]), int(meta["loops"])
        self.rng.bit_generator.state = meta["rng"]
