"""V-MPO training loop with a FIFO segment replay (thesis 003, Algorithm 2; Algorithm 1 at
replay ratio 1).

Sampler: ``n_envs`` environments stepped in one process with one batched action selection per
step, acting with π_old and the core's cached state. Every loop collects one segment of
``segment_length`` transitions per env (plus the state after it, for bootstrapping) and stores
it with the core state at its start; then as many learner batches are drawn as keep
sampled / added at ``replay_ratio``.
"""

from __future__ import annotations

import threading
from typing import Any

import gymnasium as gym
import jax
import numpy as np

from taskrl.agents.vmpo.agent import VMPOAgent, state_batch_axis
from taskrl.agents.vmpo.losses import VMPOHyperparams
from taskrl.agents.vmpo.networks import VMPONetwork
from taskrl.config import VMPOConfig
from taskrl.data.segment_replay import SegmentReplay
from taskrl.errors import TaskRLError
from taskrl.rollout.env_state import get_env_state, set_env_state
from taskrl.rollout.vector import step_envs
from taskrl.tasks.registry import make_env


def _core_kwargs(cfg: VMPOConfig) -> tuple[tuple[str, Any], ...]:
    if cfg.core == "gtrxl":
        return (("num_layers", cfg.core_layers), ("d_model", cfg.d_model),
                ("num_heads", cfg.num_heads), ("memory_len", cfg.memory_len))
    if cfg.core == "gru":
        return (("d_model", cfg.d_model),)
    return (("d_model", cfg.d_model), ("num_layers", cfg.core_layers))


class VMPOTrainer:
    def __init__(self, config: VMPOConfig) -> None:
        self.config = cfg = config
        self.envs = [make_env(cfg.env) for _ in range(cfg.n_envs)]
        self.eval_env = make_env(cfg.env)
        space = self.envs[0].action_space
        if not isinstance(space, gym.spaces.Box):
            raise TaskRLError(f"V-MPO here needs a continuous (Box) action space, {cfg.env} has {space}")
        self.act_low, self.act_high = space.low, space.high
        obs_dim = self.envs[0].observation_space.shape[0]
        act_dim = space.shape[0]
        net = VMPONetwork(act_dim, cfg.core, _core_kwargs(cfg), num_tasks=1, tanh_mean=cfg.tanh_mean)
        self.agent = VMPOAgent(obs_dim, act_dim, net, VMPOHyperparams(
            lr=cfg.lr, gamma=cfg.gamma, t_target=cfg.t_target, batch_size=cfg.batch_size,
            segment_length=cfg.segment_length, eps_eta=cfg.eps_eta,
            eps_alpha_mu=cfg.eps_alpha_mu, eps_alpha_sigma=cfg.eps_alpha_sigma,
            replay_ratio=cfg.replay_ratio, popart_beta=cfg.popart_beta,
        ), seed=cfg.seed)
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
        self.obs = np.stack([env.reset(seed=cfg.seed * 10_000 + i)[0]
                             for i, env in enumerate(self.envs)]).astype(np.float32)
        self.reset_flags = np.ones(cfg.n_envs, bool)
        self.ep_returns = np.zeros(cfg.n_envs)
        self.env_steps = 0
        self.loops = 0
        self.learner_steps = 0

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
    def _collect_segment(self, behaviour: Any) -> tuple[dict[str, np.ndarray], list[float]]:
        """One segment per env acting with ``behaviour`` params (π_old) and the cached core state."""
        cfg = self.config
        n, N = cfg.segment_length, cfg.n_envs
        seg = {k: [] for k in ("obs", "actions", "rewards", "dones", "resets")}
        start_state = self._state_to_numpy(self.core_state)
        finished: list[float] = []
        for _ in range(n):
            actions, self.core_state = self.agent.act(self.obs, self.core_state, self.reset_flags,
                                                      self.rng, params=behaviour)
            seg["obs"].append(self.obs.copy())
            seg["resets"].append(self.reset_flags.copy())
            seg["actions"].append(actions)
            next_obs, rewards, dones = step_envs(self.envs, actions, self.act_low, self.act_high,
                                                 self.ep_returns, finished)
            self.reset_flags = dones.astype(bool)
            self.obs = next_obs
            seg["rewards"].append(rewards)
            seg["dones"].append(dones)
        # The state after the last transition, for the bootstrap value (dummy action/reward).
        seg["obs"].append(self.obs.copy())
        seg["resets"].append(self.reset_flags.copy())
        seg["actions"].append(np.zeros_like(seg["actions"][0]))
        seg["rewards"].append(np.zeros(N, np.float32))
        seg["dones"].append(np.zeros(N, np.float32))
        out = {k: np.stack(v, axis=1) for k, v in seg.items()}
        out["task_ids"] = np.zeros((N, n + 1), np.int32)
        out.update({f"core/{i}": x for i, x in enumerate(start_state)})
        return out, finished

    def _draw_batches(self) -> list[tuple[dict[str, np.ndarray], Any]]:
        """Learner batches due now (Algorithm 2, line 7), each with its core start state."""
        cfg = self.config
        n_core = len(jax.tree_util.tree_leaves(self._axes))
        batches = []
        while len(self.replay) >= cfg.batch_size and self.replay.batches_due() > 0:
            batch = self.replay.sample(self.rng)
            core = self._state_from_numpy([batch.pop(f"core/{i}") for i in range(n_core)])
            batches.append((batch, core))
        return batches

    def _learn(self, batches: list[tuple[dict[str, np.ndarray], Any]], infos: list) -> None:
        for batch, core in batches:
            infos.append(self.agent.learn(batch, core))

    def train_loop(self) -> dict[str, float]:
        """Collect one segment per env, store it, and take the learner steps that are due.

        With ``concurrent_learner`` the learner steps run in a second thread while the
        sampler collects (appendix A runs them in parallel too). To stay deterministic, the
        batches are drawn before collection (so they never contain this loop's segments) and
        the sampler acts with a snapshot of π_old taken at the start of the loop.
        """
        cfg = self.config
        infos: list[dict[str, float]] = []
        if cfg.concurrent_learner:
            batches = self._draw_batches()
            behaviour = self.agent.state.target_params
            learner = threading.Thread(target=self._learn, args=(batches, infos))
            learner.start()
            segment, finished = self._collect_segment(behaviour)
            learner.join()
            self.replay.add(segment)
        else:
            segment, finished = self._collect_segment(self.agent.state.target_params)
            self.replay.add(segment)
            batches = self._draw_batches()
            self._learn(batches, infos)
        self.learner_steps += len(batches)
        self.env_steps += cfg.n_envs * cfg.segment_length
        self.loops += 1
        metrics: dict[str, float] = {}
        if finished:
            metrics["train_return"] = float(np.mean(finished))
        if infos:
            metrics.update({k: float(np.mean([i[k] for i in infos])) for k in infos[0]})
        metrics["learner_steps"] = float(self.learner_steps)
        metrics["replay_ratio"] = self.replay.replay_ratio
        return metrics

    def evaluate(self) -> dict[str, Any]:
        """Undiscounted return of the online policy's mean, ``eval_episodes`` fixed seeds."""
        returns = []
        for ep in range(self.config.eval_episodes):
            obs, _ = self.eval_env.reset(seed=10_000_000 + ep)
            state = self.agent.initial_core_state(1)
            reset = np.ones(1, bool)
            total, done = 0.0, False
            while not done:
                a, state = self.agent.act(obs[None].astype(np.float32), state, reset, None,
                                          deterministic=True, behaviour=False)
                obs, r, term, trunc, _ = self.eval_env.step(np.clip(a[0], self.act_low, self.act_high))
                total += float(r)
                done = term or trunc
                reset = np.zeros(1, bool)
            returns.append(total)
        return {"eval_return": float(np.mean(returns)), "eval_returns": returns}

    # ---- checkpoints: agent, replay, sampler (env states mid-episode, core state) -----
    def state_arrays(self) -> dict[str, np.ndarray]:
        out = {f"agent/{i:04d}": x for i, x in enumerate(self.agent.state_leaves())}
        out.update({f"replay/{k}": np.asarray(v) for k, v in self.replay.state_dict().items()})
        out.update({f"core/{i}": x for i, x in enumerate(self._state_to_numpy(self.core_state))})
        out.update({"sampler/obs": self.obs, "sampler/reset_flags": self.reset_flags,
                    "sampler/ep_returns": self.ep_returns})
        for i, env in enumerate(self.envs):
            out[f"env/{i:04d}"] = get_env_state(env)[0]
        return out

    def state_meta(self) -> dict[str, Any]:
        return {"env_steps": self.env_steps, "loops": self.loops,
                "learner_steps": self.learner_steps, "rng": self.rng.bit_generator.state,
                "envs": [get_env_state(env)[1] for env in self.envs]}

    def load_state(self, arrays: dict[str, np.ndarray], meta: dict[str, Any]) -> None:
        keys = sorted(k for k in arrays if k.startswith("agent/"))
        self.agent.load_state_leaves([arrays[k] for k in keys])
        self.replay.load_state_dict({k[7:]: v for k, v in arrays.items() if k.startswith("replay/")})
        self.env_steps, self.loops = int(meta["env_steps"]), int(meta["loops"])
        self.learner_steps = int(meta["learner_steps"])
        self.rng.bit_generator.state = meta["rng"]
        n_core = len(jax.tree_util.tree_leaves(self._axes))
        self.core_state = self._state_from_numpy([arrays[f"core/{i}"] for i in range(n_core)])
        self.obs = arrays["sampler/obs"].copy()
        self.reset_flags = arrays["sampler/reset_flags"].copy()
        self.ep_returns = arrays["sampler/ep_returns"].copy()
        for i, (env, env_meta) in enumerate(zip(self.envs, meta["envs"], strict=True)):
            set_env_state(env, arrays[f"env/{i:04d}"], env_meta)
