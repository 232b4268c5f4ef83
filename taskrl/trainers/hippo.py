"""HiPPO training loop (thesis 001 §2.5, Algorithm 2 with Algorithm 1 rollouts).

Each iteration collects ``rollout_length`` steps from ``n_envs`` envs with one batched
manager/skill action selection per step; the time-commitment schedule decides per env when the
manager chooses (Algorithm 1, lines 4–5). The schedule for the *next* step is drawn as soon as
the current one is done, so the rollout's bootstrap value knows whether the next step is a
decision (see :meth:`taskrl.agents.hippo.agent.HiPPOAgent.bootstrap_value`). Checkpoints hold
the envs mid-episode, the skill in force and the schedule, so a resumed run continues exactly.

``skills_from=<run dir>`` starts the skills from a HiPPO or DIAYN run's latest checkpoint
(thesis 001 §2.6, Fig 2.6: pretrained skills, fine-tuned, or fixed with ``train_skills=false``).

``schedule=mlsh`` is the MLSH comparison of thesis 001 §2.6 (Frans et al. 2018, hyperparameters of
their Ant Twowalk run): at every iteration k with k mod ``mlsh_period`` = 0 (60) a new task
starts — every env is reset to one new fixed configuration (reset option ``layout_seed``,
drawn from the run's RNG, kept until the next task) and the manager is re-initialised; in the
first ``mlsh_warmup`` (20) iterations of each period only the manager learns, in the remaining
40 manager and skills learn together. Deterministic and resumable (the phase follows from the
iteration count, the seeds from the checkpointed RNG).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from taskrl.agents.hippo.agent import HiPPOAgent, HiPPOHyperparams
from taskrl.agents.hippo.commitment import CommitmentStep, TimeCommitment
from taskrl.config import DIAYNConfig, HiPPOConfig, section
from taskrl.errors import TaskRLError
from taskrl.rollout.episodes import EpisodePolicy, run_episodes
from taskrl.rollout.sampler import SharedMemorySampler
from taskrl.tasks.registry import make_env
from taskrl.trainers.base import policy_rng, refuse_task
from taskrl.trainers.on_policy import OnPolicyTrainer, time_limit_fields

_ROLLOUT_KEYS = ("obs", "time_remaining", "decision", "z", "actions", "skill_log_probs",
                 "manager_log_probs", "values", "rewards", "dones")


def hyperparams_from_config(cfg: HiPPOConfig) -> HiPPOHyperparams:
    """The agent's settings: the :class:`HiPPOHyperparams` fields the config inherits."""
    return section(cfg, HiPPOHyperparams)


def robot_obs_dim_of(env: gym.Env, configured: int) -> int:
    """``configured`` if > 0, else the env's ``robot_obs_dim`` attribute (Gather / Block)."""
    if configured > 0:
        return configured
    dim = getattr(env.unwrapped, "robot_obs_dim", None)
    if dim is None:
        raise TaskRLError(
            f"{env.unwrapped.__class__.__name__} has no robot_obs_dim; set robot_obs_dim=<n> "
            "(the first n observation entries the skills see)"
        )
    return int(dim)


class HiPPOTrainer(OnPolicyTrainer):
    """HiPPO behind the :class:`Trainer` protocol; worker processes
    (:class:`SharedMemorySampler`), evaluation and checkpoints as in :class:`OnPolicyTrainer`,
    plus the skill in force and the commitment schedule."""

    def __init__(self, config: HiPPOConfig) -> None:
        self.config = cfg = config
        self.eval_env = make_env(cfg.env)
        space = self.eval_env.action_space
        if not isinstance(space, gym.spaces.Box):
            raise TaskRLError(f"HiPPO here needs a Box action space, {cfg.env} has {space}")
        self.act_low, self.act_high = space.low, space.high
        obs_dim = int(np.prod(self.eval_env.observation_space.shape))
        self.agent = HiPPOAgent(obs_dim, robot_obs_dim_of(self.eval_env, cfg.robot_obs_dim),
                                space.shape[0], hyperparams_from_config(cfg), seed=cfg.seed)
        if cfg.skills_from:
            try:
                self.agent.load_skills(*load_pretrained_skills(Path(cfg.skills_from), cfg.seed))
            except ValueError as exc:
                raise TaskRLError(f"skills_from={cfg.skills_from}: skill network shapes differ "
                                  f"({exc}); use the same robot, n_skills and skill_hidden") from exc
        self.rng = np.random.default_rng(cfg.seed)
        self.commitment = TimeCommitment(cfg.n_envs, cfg.p_min, cfg.p_max, self.rng)
        # Env i starts from seed `seed * 10_000 + i` whatever the worker count.
        self.sampler = SharedMemorySampler(cfg.env, cfg.n_envs, n_workers=cfg.sampler_workers,
                                           seed=cfg.seed * 10_000)
        self.obs = self.sampler.reset()
        self.z = np.zeros(cfg.n_envs, np.int32)
        self.next_step = self.commitment.step()
        self.env_steps = 0
        self.loops = 0

    # ---- one iteration (thesis 001 Algorithm 2, lines 3–7) -----------------------------------------
    def collect_rollout(self) -> tuple[dict[str, np.ndarray], list[float]]:
        """``rollout_length`` steps of every env with the stochastic hierarchy (thesis 001 Algorithm 1):
        the rollout dict :meth:`HiPPOAgent.update` takes, and the returns of the episodes that
        finished in it."""
        cfg = self.config
        buf: dict[str, list] = {k: [] for k in _ROLLOUT_KEYS}
        finished: list[float] = []
        results = []
        for _ in range(cfg.rollout_length):
            step = self.next_step
            z, actions, skill_lp, manager_lp, values = self.agent.act(
                self.obs, step.time_remaining, step.decision, self.z, self.rng)
            res = self.sampler.step(actions, self.act_low, self.act_high)
            finished.extend(res.finished)
            results.append(res)
            dones = res.dones
            for k, v in zip(_ROLLOUT_KEYS, (self.obs, step.time_remaining, step.decision, z,
                                            actions, skill_lp, manager_lp, values, res.rewards,
                                            dones), strict=True):
                buf[k].append(v)
            self.obs, self.z = res.obs, z
            self.commitment.reset(dones > 0)  # a new episode starts with a decision
            self.next_step = self.commitment.step()
        rollout = {k: np.stack(v) for k, v in buf.items()}
        # time limits: the agent bootstraps a truncation from b(final_obs, z) (interface 2)
        rollout.update(time_limit_fields(results))
        nxt = self.next_step
        rollout["last_values"] = self.agent.bootstrap_value(
            self.obs, nxt.time_remaining, nxt.decision, self.z)
        return rollout, finished

    def _mlsh_new_task(self) -> None:
        """MLSH: one new fixed env configuration for every env, fresh episodes and schedule, a
        re-initialised manager (module docstring)."""
        cfg = self.config
        layout, manager_seed = (int(x) for x in self.rng.integers(2**31, size=2))
        self.agent.reset_manager(manager_seed)
        seeds = [int(x) for x in self.rng.integers(2**31, size=cfg.n_envs)]
        self.obs = self.sampler.reset(seeds, [{"layout_seed": layout}] * cfg.n_envs)
        self.commitment.reset(np.ones(cfg.n_envs, bool))
        self.z = np.zeros(cfg.n_envs, np.int32)
        self.next_step = self.commitment.step()

    def loop_size(self) -> tuple[int, bool, str]:
        """Env steps per loop, whether exact, and why (:func:`taskrl.run.budget_note`)."""
        cfg = self.config
        return (cfg.rollout_length * cfg.n_envs, True,
                f"n_envs {cfg.n_envs} × rollout_length {cfg.rollout_length}")

    def train_loop(self) -> dict[str, float]:
        cfg = self.config
        phase: dict[str, float] = {}
        train_skills = None
        if cfg.schedule == "mlsh":
            k = self.loops % cfg.mlsh_period
            if k == 0:
                self._mlsh_new_task()
            train_skills = None if k >= cfg.mlsh_warmup else False
            phase = {"mlsh_joint": float(k >= cfg.mlsh_warmup),
                     "mlsh_task": float(self.loops // cfg.mlsh_period)}
        rollout, finished = self.collect_rollout()
        metrics = (self.agent.update(rollout) if train_skills is None
                   else self.agent.update(rollout, train_skills=train_skills))
        metrics.update(phase)
        self.env_steps += cfg.rollout_length * cfg.n_envs
        self.loops += 1
        if finished:
            metrics["train_return"] = float(np.mean(finished))
        metrics["batch_reward_mean"] = float(rollout["rewards"].mean())
        metrics["mean_period"] = float(rollout["decision"].size / max(rollout["decision"].sum(), 1))
        metrics["skill_usage_entropy"] = _usage_entropy(rollout["z"][rollout["decision"]],
                                                        cfg.n_skills)
        return metrics

    # ---- evaluation -------------------------------------------------------------------
    def evaluate_on(self, env: gym.Env, episodes: int, seed: int) -> list[float]:
        """Returns of ``episodes`` episodes of the deterministic hierarchy (argmax skill, mean
        action; periods still drawn from the schedule with a Generator seeded by ``seed``) on
        ``env``, reset with seeds ``seed, seed + 1, …``."""
        policy = self.acting_policy(rng=np.random.default_rng(seed))
        ep = run_episodes([env], policy, n_episodes=episodes, seeds=range(seed, seed + episodes))
        return ep.returns.tolist()

    def acting_policy(self, deterministic: bool = True, rng: np.random.Generator | None = None,
                      task: Any = None) -> EpisodePolicy:
        """:meth:`taskrl.trainers.base.Trainer.acting_policy`: the hierarchy (deterministic:
        argmax skill and mean action), a skill period drawn from the schedule with ``rng``;
        a step where every row is ``first`` starts a fresh schedule."""
        refuse_task(task, "HiPPO")
        gen, cfg = policy_rng(rng), self.config
        state: dict[str, Any] = {}

        def policy(obs: np.ndarray, first: np.ndarray) -> np.ndarray:
            if first.all() or len(state.get("z", ())) != len(obs):  # a fresh schedule, no skill
                state["tc"] = TimeCommitment(len(obs), cfg.p_min, cfg.p_max, gen)
                state["z"] = np.zeros(len(obs), np.int32)
            step = state["tc"].step()
            state["z"], a, *_ = self.agent.act(obs, step.time_remaining, step.decision,
                                               state["z"], gen, deterministic=deterministic)
            return a

        return policy

    # ---- checkpoints ------------------------------------------------------------------
    def state_arrays(self) -> dict[str, np.ndarray]:
        out = super().state_arrays()
        out["sampler/z"] = self.z
        out.update({f"commitment/{k}": v for k, v in self.commitment.state_arrays().items()})
        out.update({f"next_step/{k}": v for k, v in self.next_step._asdict().items()})
        return out

    def load_state(self, arrays: dict[str, np.ndarray], meta: dict[str, Any]) -> None:
        super().load_state(arrays, meta)
        self.z = arrays["sampler/z"].copy()
        self.commitment.load_state_arrays(
            {k: arrays[f"commitment/{k}"] for k in ("period", "count", "pending")})
        self.next_step = CommitmentStep(*(arrays[f"next_step/{k}"].copy()
                                          for k in CommitmentStep._fields))


def _usage_entropy(z: np.ndarray, n: int) -> float:
    """Entropy (nats) of the empirical distribution of the skills chosen at decisions."""
    if z.size == 0:
        return 0.0
    p = np.bincount(z, minlength=n) / z.size
    p = p[p > 0]
    return float(-(p * np.log(p)).sum())


def resolve_run_dir(path: Path, seed: int | None = None) -> Path:
    """``path`` if it is a run directory (has ``config.yaml``); else a run directory inside it
    (``runs/<preset>`` as ``taskrl train`` lays them out, ``seed<s>-<timestamp>``): the latest
    of seed ``seed`` if there is one, else the last by name. So a preset names its skills'
    source by preset (``skills_from=runs/diayn-hopperblock``) and seed s fine-tunes the skills
    of pre-training seed s."""
    if (path / "config.yaml").exists():
        return path
    runs = sorted(p for p in path.glob("*") if (p / "config.yaml").exists()) if (
        path.is_dir()) else []
    if not runs:
        hint = f"; train one first: taskrl train {path.name}" if path.parent.name == "runs" else ""
        raise TaskRLError(f"skills_from={path} is not a run directory (no config.yaml) and "
                          f"holds none{hint}")
    same_seed = [p for p in runs if p.name.startswith(f"seed{seed}-")]
    return (same_seed or runs)[-1]


def load_skill_params(run_dir: Path) -> Any:
    """The skill parameters of the latest checkpoint of the HiPPO (or DIAYN) run in ``run_dir``
    (pretrained skills; the run may be on another env with the same robot)."""
    return load_pretrained_skills(run_dir)[0]


def load_pretrained_skills(run_dir: Path, seed: int | None = None) -> tuple[Any, Any]:
    """``(skill parameters, observation normaliser state)`` of the latest checkpoint of the
    HiPPO or DIAYN run in ``run_dir`` (:meth:`HiPPOAgent.load_skills` takes both)."""
    from taskrl.checkpoint import list_checkpoints, load_checkpoint
    from taskrl.rundir import load_config

    run_dir = resolve_run_dir(run_dir, seed)
    source = load_config(run_dir)
    if not isinstance(source, (HiPPOConfig, DIAYNConfig)):
        raise TaskRLError(f"skills_from={run_dir} is a {source.algo} run; it must be a hippo or "
                          "diayn run")
    ckpts = list_checkpoints(run_dir / "checkpoints")
    if not ckpts:
        raise TaskRLError(f"skills_from={run_dir} has no checkpoint; train it first")
    env = make_env(source.env)
    agent = HiPPOAgent(int(np.prod(env.observation_space.shape)),
                       robot_obs_dim_of(env, source.robot_obs_dim), env.action_space.shape[0],
                       hyperparams_from_config(source), seed=0)
    env.close()
    arrays, _ = load_checkpoint(ckpts[-1])
    agent.load_state_leaves([arrays[k] for k in sorted(k for k in arrays if k.startswith("agent/"))])
    return agent.state.skills, agent.state.obs_norm
