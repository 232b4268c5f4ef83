"""Generalized Hindsight: any off-policy agent with any relabeler on any task family
(thesis 001, Algorithm 3).

The agent (``agent=sac|td3``, :data:`taskrl.registry.AGENTS`) and the relabeler
(:data:`taskrl.registry.RELABELERS`) are looked up by name; what a relabeler needs is read from
its declared traits (``needs_value``: the agent's V(s, z) goes into the context). A gymnasium
id is a one-task family (relabeler ``none``; the replay stores its stepped rewards).
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from taskrl.agents.offpolicy import make_offpolicy_agent
from taskrl.checkpoint import arrays_to_leaves, leaves_to_arrays, prefixed, unprefixed
from taskrl.config import GHConfig
from taskrl.data import ReplayBuffer, TrajectoryCache
from taskrl.data.trajectory import Trajectory
from taskrl.registry import RELABELERS
from taskrl.relabel import RelabelContext, make_relabeler
from taskrl.rollout import collect_episode, evaluate_with_metrics
from taskrl.rollout.env_state import get_env_state, set_env_state
from taskrl.rollout.episodes import EVAL_SEED
from taskrl.tasks.registry import make_family


def eval_tasks(family: Any, n: int) -> np.ndarray:
    """The family's fixed evaluation tasks: its own set when ``n`` is 0 (what runs written
    before the ``eval_tasks`` field used), else ``n`` of them drawn the same way."""
    if n == 0 or n == family.n_eval_tasks:
        return family.eval_tasks()
    own = vars(family).get("n_eval_tasks")
    family.n_eval_tasks = n  # the family's own rule (e.g. evenly spaced angles) with n tasks
    try:
        return family.eval_tasks()
    finally:
        if own is None:
            del family.n_eval_tasks
        else:
            family.n_eval_tasks = own


class HindsightTrainer:
    """thesis 001 Algorithm 3: roll out on z ~ T, relabel (line 5), store original + relabeled
    transitions (lines 6-9), then ``updates_per_loop`` agent updates (line 10)."""

    def __init__(self, config: GHConfig) -> None:
        self.config = cfg = config
        self.family = make_family(cfg.env)
        obs_dim = self.family.observation_space.shape[0]
        act_dim = self.family.action_space.shape[0]
        task_dim = self.family.task_dim
        self.agent = make_offpolicy_agent(cfg.agent, obs_dim, act_dim, task_dim, cfg, cfg.seed)
        self.buffer = ReplayBuffer(cfg.replay_size, obs_dim, act_dim, task_dim)
        entry = RELABELERS.get(cfg.relabeler)
        self.cache = TrajectoryCache(cfg.cache_size if entry.trait("needs_cache") else 1,
                                     self.family.horizon, obs_dim, act_dim)
        self.relabeler = make_relabeler(cfg.relabeler, k=cfg.n_candidates, m=cfg.n_relabels)
        self._needs_value = bool(entry.trait("needs_value"))
        self.rng = np.random.default_rng(cfg.seed)
        self.family.reset(seed=cfg.seed)  # the family's own RNG (initial states), checkpointed
        self.eval_tasks = eval_tasks(self.family, cfg.eval_tasks)
        self._eval_envs = [make_family(cfg.env) for _ in self.eval_tasks]
        self.env_steps = 0
        self.loops = 0
        self.episodes = 0

    def _context(self) -> RelabelContext:
        return RelabelContext(
            family=self.family, gamma=self.config.gamma, rng=self.rng, cache=self.cache,
            value_fn=self.agent.value if self._needs_value else None,
            own_candidate=self.config.own_candidate,
        )

    def loop_size(self) -> tuple[int, bool, str]:
        """Env steps per loop, whether exact, and why (:func:`taskrl.run.budget_note`): whole
        episodes until ``steps_per_loop``; exact where every episode runs to the horizon (the
        point families, ``batch_dynamics``)."""
        cfg, fam = self.config, self.family
        how = f"whole episodes until steps_per_loop={cfg.steps_per_loop}"
        if getattr(fam, "batch_dynamics", False):
            h = fam.horizon
            return -(-cfg.steps_per_loop // h) * h, True, how + f" of {h} steps each"
        return cfg.steps_per_loop, False, how

    def train_loop(self) -> dict[str, float]:
        cfg = self.config
        t0 = time.perf_counter()
        trajs, returns, steps = [], [], 0
        while steps < cfg.steps_per_loop:
            z = self.next_task()
            traj, ret = collect_episode(self.family, self.agent, z, self.rng)
            trajs.append(traj)
            returns.append(ret)
            steps += len(traj)
        t1 = time.perf_counter()
        metrics = self.store(trajs, returns)
        t2 = time.perf_counter()
        batches = self.sample_batches()
        if batches is not None:
            metrics.update(self.agent.update_many(batches))
        t3 = time.perf_counter()
        metrics.update({
            "time/collect_s": t1 - t0, "time/relabel_s": t2 - t1, "time/update_s": t3 - t2,
        })
        return metrics

    # ---- the steps of a loop (also driven, for many seeds at once, by
    # taskrl.trainers.hindsight_vectorized) -----------------------------------------------
    def next_task(self) -> np.ndarray:
        """z ~ T for the next episode (Algorithm 3, line 3), from the run's RNG."""
        return self.family.sample_tasks(self.rng, 1)[0]

    def store(self, trajs: list[Trajectory], returns: list[float]) -> dict[str, float]:
        """Relabel (Algorithm 3, line 5), store the original and relabeled copies (lines
        6-9), count the loop; returns ``train_return`` and the relabeler's diagnostics
        (``relabel/<key>``, interface 1 of plan 4; non-finite values left out)."""
        relabeled = self.relabeler.select(trajs, self._context())
        for traj, extra in zip(trajs, relabeled, strict=True):
            if self.config.store_own_once:  # the original code's add_path (GHConfig)
                own = np.asarray(traj.z, np.float32)
                extra = [z for z in extra if not np.array_equal(np.asarray(z, np.float32), own)]
            self.buffer.add_trajectory(self.family, traj, [traj.z, *extra])
            self.cache.add(traj)
        self.env_steps += sum(len(t) for t in trajs)
        self.episodes += len(trajs)
        self.loops += 1
        metrics: dict[str, float] = {"train_return": float(np.mean(returns))}
        diagnostics = getattr(self.relabeler, "diagnostics", None)
        if callable(diagnostics):
            for key, value in diagnostics().items():
                if np.isfinite(value):
                    metrics[f"relabel/{key}"] = float(value)
        return metrics

    def sample_batches(self) -> dict[str, np.ndarray] | None:
        """The minibatches of this loop's updates (Algorithm 3, line 10), ``(updates_per_loop,
        batch_size, ...)``, or None before ``warmup_steps`` (no RNG draw then)."""
        cfg = self.config
        if self.env_steps < cfg.warmup_steps or cfg.updates_per_loop == 0:
            return None
        idx = self.buffer.sample_indices(self.rng, (cfg.updates_per_loop, cfg.batch_size))
        return self.buffer.gather(idx)

    def reset_eval_envs(self) -> None:
        """Reseed the eval envs, so an evaluation depends only on the policy."""
        for i, env in enumerate(self._eval_envs):
            env.reset(seed=EVAL_SEED + i)

    @staticmethod
    def eval_result(returns: np.ndarray, metrics: dict[str, np.ndarray] | None = None
                    ) -> dict[str, Any]:
        out: dict[str, Any] = {"eval_return": float(np.mean(returns)),
                               "eval_returns": returns.tolist()}
        for name, values in (metrics or {}).items():  # the family's step_metrics
            out[name] = float(np.mean(values))
            out[f"{name}_per_task"] = np.asarray(values).tolist()
        return out

    def evaluate(self) -> dict[str, Any]:
        """Return of the deterministic policy on each fixed eval task (``eval_tasks`` of them,
        in lockstep: one batched policy call per step; envs reseeded first), and the means of
        the family's :meth:`~taskrl.tasks.base.TaskFamily.step_metrics` (logged as
        ``eval/<name>``)."""
        self.reset_eval_envs()
        returns, metrics = evaluate_with_metrics(
            lambda: make_family(self.config.env), self.agent, self.eval_tasks, self._eval_envs
        )
        return self.eval_result(returns, metrics)

    def acting_policy(self, deterministic: bool = True, rng: np.random.Generator | None = None,
                      task: Any = None) -> Any:
        """:meth:`taskrl.trainers.base.Trainer.acting_policy` for one task z (a vector of the
        family's ``task_dim``, checked: :meth:`~taskrl.tasks.base.TaskFamily.check_task`), or
        one per row ``(N, task_dim)``; deterministic: tanh of the mean, as the evaluation."""
        from taskrl.errors import TaskRLError
        from taskrl.trainers.base import policy_rng

        if task is None:
            raise TaskRLError(f"{self.config.env} policies act for a task: pass task= a vector "
                              f"of {self.family.task_dim} numbers (e.g. one of the run's eval "
                              "tasks, or family.sample_tasks(rng, 1)[0])")
        z = np.asarray(task, np.float32)
        z = self.family.check_task(z) if z.ndim <= 1 else np.stack(
            [self.family.check_task(row) for row in z])
        gen = None if deterministic else policy_rng(rng)

        def policy(obs: np.ndarray, first: np.ndarray) -> np.ndarray:
            tasks = np.broadcast_to(z, (len(obs), z.shape[-1]))
            return self.agent.act(obs, tasks, gen, deterministic)

        return policy

    # ---- checkpoint state -------------------------------------------------------------
    def state_arrays(self) -> dict[str, np.ndarray]:
        return {**leaves_to_arrays(self.agent.state_leaves()),
                **prefixed("buffer", self.buffer.state_dict()),
                **prefixed("cache", self.cache.state_dict())}

    def state_meta(self) -> dict[str, Any]:
        return {
            "env_steps": self.env_steps, "loops": self.loops, "episodes": self.episodes,
            "rng": self.rng.bit_generator.state, "env": get_env_state(self.family)[1],
        }

    def load_state(self, arrays: dict[str, np.ndarray], meta: dict[str, Any]) -> None:
        self.agent.load_state_leaves(arrays_to_leaves(arrays))
        self.buffer.load_state_dict(unprefixed(arrays, "buffer"))
        self.cache.load_state_dict(unprefixed(arrays, "cache"))
        self.env_steps = int(meta["env_steps"])
        self.loops = int(meta["loops"])
        self.episodes = int(meta["episodes"])
        self.rng.bit_generator.state = meta["rng"]
        if "env" in meta:
            set_env_state(self.family, np.zeros(0), meta["env"])
