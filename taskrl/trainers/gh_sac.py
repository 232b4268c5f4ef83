"""Generalized Hindsight with multi-task SAC (thesis 001, Algorithm 3)."""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from taskrl.agents.sac import SACAgent, SACHyperparams
from taskrl.config import GHConfig
from taskrl.data import ReplayBuffer, TrajectoryCache
from taskrl.relabel import RelabelContext, make_relabeler
from taskrl.rollout import collect_episode, evaluate_on_tasks
from taskrl.tasks import make_family


class GHSACTrainer:
    """Algorithm 3: roll out on z ~ T, relabel (line 5), store original + relabeled
    transitions (lines 6-9), then ``updates_per_loop`` SAC steps (line 10)."""

    def __init__(self, config: GHConfig) -> None:
        self.config = config
        self.family = make_family(config.env)
        obs_dim = self.family.observation_space.shape[0]
        act_dim = self.family.action_space.shape[0]
        task_dim = self.family.task_dim
        self.agent = SACAgent(
            obs_dim, act_dim, task_dim,
            SACHyperparams(hidden=config.hidden, gamma=config.gamma, tau=config.tau, lr=config.lr),
            seed=config.seed,
        )
        self.buffer = ReplayBuffer(config.replay_size, obs_dim, act_dim, task_dim)
        self.cache = TrajectoryCache(config.cache_size, self.family.horizon, obs_dim, act_dim)
        self.relabeler = make_relabeler(config.relabeler, k=config.n_candidates, m=config.n_relabels)
        self.rng = np.random.default_rng(config.seed)
        self.eval_tasks = self.family.eval_tasks()
        self._eval_envs = [make_family(config.env) for _ in self.eval_tasks]
        self.env_steps = 0
        self.loops = 0
        self.episodes = 0

    def _context(self) -> RelabelContext:
        uses_value = self.config.relabeler in ("advantage", "air")
        return RelabelContext(
            family=self.family, gamma=self.config.gamma, rng=self.rng, cache=self.cache,
            value_fn=self.agent.value if uses_value else None,
        )

    def train_loop(self) -> dict[str, float]:
        cfg = self.config
        t0 = time.perf_counter()
        trajs, returns, steps = [], [], 0
        while steps < cfg.steps_per_loop:
            z = self.family.sample_tasks(self.rng, 1)[0]
            traj, ret = collect_episode(self.family, self.agent, z, self.rng)
            trajs.append(traj)
            returns.append(ret)
            steps += len(traj)
        t1 = time.perf_counter()
        relabeled = self.relabeler.select(trajs, self._context())
        for traj, extra in zip(trajs, relabeled, strict=True):
            self.buffer.add_trajectory(self.family, traj, [traj.z, *extra])
            self.cache.add(traj)
        t2 = time.perf_counter()
        self.env_steps += steps
        self.episodes += len(trajs)
        self.loops += 1
        metrics: dict[str, float] = {"train_return": float(np.mean(returns))}
        if self.env_steps >= cfg.warmup_steps and cfg.updates_per_loop > 0:
            idx = self.buffer.sample_indices(self.rng, (cfg.updates_per_loop, cfg.batch_size))
            metrics.update(self.agent.update_many(self.buffer.gather(idx)))
        t3 = time.perf_counter()
        metrics.update({
            "time/collect_s": t1 - t0, "time/relabel_s": t2 - t1, "time/update_s": t3 - t2,
        })
        return metrics

    def evaluate(self) -> dict[str, Any]:
        returns = evaluate_on_tasks(
            lambda: make_family(self.config.env), self.agent, self.eval_tasks, self._eval_envs
        )
        return {"eval_return": float(np.mean(returns)), "eval_returns": returns.tolist()}

    # ---- checkpoint state -------------------------------------------------------------
    def state_arrays(self) -> dict[str, np.ndarray]:
        out = {f"agent/{i:04d}": x for i, x in enumerate(self.agent.state_leaves())}
        out.update({f"buffer/{k}": np.asarray(v) for k, v in self.buffer.state_dict().items()})
        out.update({f"cache/{k}": np.asarray(v) for k, v in self.cache.state_dict().items()})
        return out

    def state_meta(self) -> dict[str, Any]:
        return {
            "env_steps": self.env_steps, "loops": self.loops, "episodes": self.episodes,
            "rng": self.rng.bit_generator.state,
        }

    def load_state(self, arrays: dict[str, np.ndarray], meta: dict[str, Any]) -> None:
        agent_keys = sorted(k for k in arrays if k.startswith("agent/"))
        self.agent.load_state_leaves([arrays[k] for k in agent_keys])
        self.buffer.load_state_dict({k[7:]: v for k, v in arrays.items() if k.startswith("buffer/")})
        self.cache.load_state_dict({k[6:]: v for k, v in arrays.items() if k.startswith("cache/")})
        self.env_steps = int(meta["env_steps"])
        self.loops = int(meta["loops"])
        self.episodes = int(meta["episodes"])
        self.rng.bit_generator.state = meta["rng"]
