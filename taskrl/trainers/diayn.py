"""DIAYN skill pre-training (Eysenbach et al. 2019, Algorithm 1) on HiPPO's skill network, so a
HiPPO run loads the result with ``skills_from=`` (thesis 001 §2.6: "we use DIAYN to train 6
differentiated subpolicies in an environment without any walls").

Each episode of each env draws one skill z ~ p(z) = uniform{0..n−1} from the run's RNG and keeps
it to the end (DIAYN); the skills act through :class:`~taskrl.agents.hippo.agent.HiPPOAgent`
with its manager never deciding (``decision`` is always False, so its loss term is empty), and
see the time-remaining input of HiPPO's commitment schedule (p ~ uniform{P_min..P_max}, counted
down as in HiPPO) so that their inputs look as they will under a manager. The env reward is
replaced by DIAYN's pseudo-reward r_t = log q_φ(z | s_{t+1}) − log p(z)
(:mod:`taskrl.agents.diayn.discriminator`; s_{t+1} is the episode's last observation where it
ended), and the skills and the latent baseline b(s, z) learn with HiPPO's PPO update (PPO
underneath, as the issue allows). After each policy update the discriminator takes
``disc_updates`` Adam steps of cross-entropy on the iteration's (s_{t+1}, z).

SNN skills (Florensa et al. 2017, "Stochastic Neural Networks for Hierarchical RL"; thesis
001 §2.6's Gather skills) are the same loop with ``mi_bonus=grid``: the network is already
theirs (a categorical latent held for the episode, integrated bilinearly with the observation),
the discriminator gives way to their mutual-information bonus on a grid of centre-of-mass
positions, r_t = α (log p̂(z_t | cell(s_{t+1})) − log p(z)) with p̂(z | c) = n(c, z) / n(c) the
skills' visit counts of cell c in this iteration's batch, plus the proxy reward
``speed_reward_coef`` · ‖Δ position‖ per step (their "speed of the centre of mass"; use
``disc_input=com`` on an env with ``com_obs=true``).

Approximation: at a time-limit truncation where the commitment count also ends, the agent
bootstraps with the manager's mixture E_z b(s', z) instead of b(s', z_t) (HiPPO's own rule; the
skill would go on under DIAYN): about one truncation in p̄.

Evaluation: every skill in turn for ``eval_episodes`` episodes each (deterministic mean action)
on the training env; ``eval_return`` is the mean intrinsic return per episode, also logged:
``eval_disc_accuracy`` (how often q's argmax — with ``mi_bonus=grid`` the most frequent skill
of the cell over the evaluation's visits — names the skill on the visited states; chance is
1/n) and ``eval_env_return`` (the env's own reward).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from taskrl.agents.diayn.discriminator import Discriminator
from taskrl.agents.hippo.commitment import TimeCommitment
from taskrl.checkpoint import arrays_to_leaves, leaves_to_arrays
from taskrl.config import DIAYNConfig
from taskrl.errors import TaskRLError
from taskrl.rollout.episodes import EVAL_SEED, EpisodePolicy, run_episodes
from taskrl.trainers.base import policy_rng
from taskrl.trainers.hippo import _ROLLOUT_KEYS, HiPPOTrainer
from taskrl.trainers.on_policy import time_limit_fields

DISC_PREFIX = "diayn_disc"


class DIAYNTrainer(HiPPOTrainer):
    """DIAYN behind the :class:`Trainer` protocol (module docstring); checkpoints add the
    discriminator's state and the skill of each env's episode."""

    def __init__(self, config: DIAYNConfig) -> None:
        super().__init__(config)
        cfg = self.config
        obs_dim = int(np.prod(self.eval_env.observation_space.shape))
        if cfg.disc_input == "com" and obs_dim < 2:
            raise TaskRLError(f"disc_input=com needs the env's position in its last two "
                              f"observation entries; {cfg.env} has {obs_dim}")
        feat_dim = self.agent.robot_obs_dim if cfg.disc_input == "robot" else 2
        self.disc = Discriminator(feat_dim, cfg.n_skills, cfg.disc_hidden, cfg.disc_lr,
                                  seed=cfg.seed + 1)
        self.z = self.rng.integers(cfg.n_skills, size=cfg.n_envs).astype(np.int32)

    def features(self, obs: np.ndarray) -> np.ndarray:
        """What q(z|s) sees of ``obs (..., d)``: the robot part or the last two entries."""
        if self.config.disc_input == "robot":
            return obs[..., : self.agent.robot_obs_dim]
        return obs[..., -2:]

    def intrinsic_reward(self, feats: np.ndarray, z: np.ndarray,
                         prev_feats: np.ndarray | None = None
                         ) -> tuple[np.ndarray, np.ndarray]:
        """``(reward, correct)`` for next-state features ``feats (..., f)`` under skills
        ``z (...)``: α · (DIAYN's or SNN's bonus) [+ the proxy speed reward from
        ``prev_feats``]; ``correct``: whether the estimate's most likely skill is z."""
        cfg = self.config
        if cfg.mi_bonus == "discriminator":
            bonus, correct = self.disc.reward(feats, z)
        else:
            bonus, correct = grid_bonus(feats, z, cfg.n_skills, cfg.grid_cell)
        r = cfg.mi_coef * bonus
        if cfg.speed_reward_coef > 0 and prev_feats is not None:
            r = r + cfg.speed_reward_coef * np.linalg.norm(feats - prev_feats, axis=-1)
        return r.astype(np.float32), correct

    def collect_rollout(self) -> tuple[dict[str, np.ndarray], list[float]]:
        """``rollout_length`` steps with one skill per episode; rewards are DIAYN's."""
        cfg = self.config
        buf: dict[str, list] = {k: [] for k in _ROLLOUT_KEYS}
        finished: list[float] = []
        results, next_feats, prev_feats, env_rewards = [], [], [], []
        no_decision = np.zeros(cfg.n_envs, bool)
        for _ in range(cfg.rollout_length):
            step = self.next_step
            z, actions, skill_lp, manager_lp, values = self.agent.act(
                self.obs, step.time_remaining, no_decision, self.z, self.rng)
            res = self.sampler.step(actions, self.act_low, self.act_high)
            results.append(res)
            prev_feats.append(self.features(self.obs))
            next_feats.append(self.features(res.final_obs))
            env_rewards.append(res.rewards)
            dones = res.dones
            for k, v in zip(_ROLLOUT_KEYS, (self.obs, step.time_remaining, no_decision, z,
                                            actions, skill_lp, manager_lp, values, res.rewards,
                                            dones), strict=True):
                buf[k].append(v)
            ended = dones > 0
            self.obs = res.obs
            self.z = np.where(ended, self.rng.integers(cfg.n_skills, size=cfg.n_envs),
                              z).astype(np.int32)
            self.commitment.reset(ended)
            self.next_step = self.commitment.step()
        rollout = {k: np.stack(v) for k, v in buf.items()}
        feats = np.stack(next_feats)
        rollout["rewards"], correct = self.intrinsic_reward(feats, rollout["z"],
                                                            np.stack(prev_feats))
        # episode returns in intrinsic reward (the sampler's are the env's)
        ret = getattr(self, "_intrinsic_returns", np.zeros(cfg.n_envs))
        for t in range(cfg.rollout_length):
            ret = ret + rollout["rewards"][t]
            ended = rollout["dones"][t] > 0
            finished.extend(ret[ended].tolist())
            ret = np.where(ended, 0.0, ret)
        self._intrinsic_returns = ret
        rollout.update(time_limit_fields(results))
        nxt = self.next_step
        rollout["last_values"] = self.agent.bootstrap_value(
            self.obs, nxt.time_remaining, np.zeros(cfg.n_envs, bool), self.z)
        self._last = {"feats": feats.reshape(-1, feats.shape[-1]),
                      "z": rollout["z"].reshape(-1), "correct": correct,
                      "env_reward": np.stack(env_rewards)}
        return rollout, finished

    def train_loop(self) -> dict[str, float]:
        cfg = self.config
        rollout, finished = self.collect_rollout()
        metrics = self.agent.update(rollout)
        last = self._last
        if cfg.mi_bonus == "discriminator":
            metrics.update(self.disc.update(last["feats"], last["z"], cfg.disc_updates,
                                            cfg.disc_batch_size))
        self.env_steps += cfg.rollout_length * cfg.n_envs
        self.loops += 1
        if finished:
            metrics["train_return"] = float(np.mean(finished))
        metrics["batch_reward_mean"] = float(rollout["rewards"].mean())
        metrics["disc_rollout_accuracy"] = float(last["correct"].mean())
        metrics["env_reward_mean"] = float(last["env_reward"].mean())
        return metrics

    # ---- evaluation -------------------------------------------------------------------
    def evaluate_skills(self, env: gym.Env, episodes_per_skill: int, seed: int
                        ) -> dict[str, Any]:
        """Each skill for ``episodes_per_skill`` episodes (mean action; periods drawn with a
        Generator seeded by ``seed``): intrinsic return, discriminator accuracy and env return
        per skill, from episodes reset with seeds ``seed, seed + 1, …``."""
        cfg = self.config
        n = cfg.n_skills * episodes_per_skill
        rng = np.random.default_rng(seed)
        state: dict[str, Any] = {"episode": -1}

        def policy(obs: np.ndarray, first: np.ndarray) -> np.ndarray:
            if first.all():
                state["episode"] += 1
                state["tc"] = TimeCommitment(len(obs), cfg.p_min, cfg.p_max, rng)
            z = np.full(len(obs), state["episode"] % cfg.n_skills, np.int32)
            step = state["tc"].step()
            _, a, *_ = self.agent.act(obs, step.time_remaining, np.zeros(len(obs), bool), z,
                                      rng, deterministic=True)
            return a

        ep = run_episodes([env], policy, n_episodes=n, seeds=range(seed, seed + n),
                          keep_transitions=True)
        assert ep.transitions is not None
        z = [np.full(len(t["next_obs"]), k % cfg.n_skills, np.int32)
             for k, t in enumerate(ep.transitions)]
        feats = [self.features(t["next_obs"]) for t in ep.transitions]
        prev = [self.features(t["obs"]) for t in ep.transitions]
        if cfg.mi_bonus == "grid":  # one estimate over all the evaluation's visits
            r_all, c_all = self.intrinsic_reward(np.concatenate(feats), np.concatenate(z),
                                                 np.concatenate(prev))
            cuts = np.cumsum([len(x) for x in z])[:-1]
            per_ep = list(zip(np.split(r_all, cuts), np.split(c_all, cuts), strict=True))
        else:
            per_ep = [self.intrinsic_reward(f, zz, pf) for f, zz, pf in
                      zip(feats, z, prev, strict=True)]
        intrinsic = [float(r.sum()) for r, _ in per_ep]
        correct = [float(c.mean()) for _, c in per_ep]
        return {"eval_return": float(np.mean(intrinsic)), "eval_returns": intrinsic,
                "eval_disc_accuracy": float(np.mean(correct)),
                "eval_env_return": float(np.mean(ep.returns))}

    def evaluate(self) -> dict[str, Any]:
        return self.evaluate_skills(self.eval_env, self.config.eval_episodes, seed=EVAL_SEED)

    def acting_policy(self, deterministic: bool = True, rng: np.random.Generator | None = None,
                      task: Any = None) -> EpisodePolicy:
        """:meth:`taskrl.trainers.base.Trainer.acting_policy` of one skill: ``task`` is the
        skill index k (0 ≤ k < n_skills), its action (deterministic: the mean) at every step."""
        cfg = self.config
        if isinstance(task, np.ndarray) and task.size == 1:
            task = task.item()
        if isinstance(task, bool) or not isinstance(task, (int, np.integer)) \
                or not 0 <= int(task) < cfg.n_skills:
            raise TaskRLError(f"DIAYN policies act per skill: pass task=k with 0 <= k < "
                              f"{cfg.n_skills} (n_skills), not {task!r}")
        gen = policy_rng(rng)
        skill = int(task)
        state: dict[str, Any] = {}

        def policy(obs: np.ndarray, first: np.ndarray) -> np.ndarray:
            n = len(obs)
            if first.all() or state.get("n") != n:  # the skills see the schedule's time input
                state["tc"], state["n"] = TimeCommitment(n, cfg.p_min, cfg.p_max, gen), n
            step = state["tc"].step()
            _, a, *_ = self.agent.act(obs, step.time_remaining, np.zeros(n, bool),
                                      np.full(n, skill, np.int32), gen,
                                      deterministic=deterministic)
            return a

        return policy

    def evaluate_on(self, env: gym.Env, episodes: int, seed: int) -> list[float]:
        return self.evaluate_skills(env, max(1, episodes // self.config.n_skills),
                                    seed)["eval_returns"]

    # ---- checkpoints ------------------------------------------------------------------
    def state_arrays(self) -> dict[str, np.ndarray]:
        out = super().state_arrays()
        out.update(leaves_to_arrays(self.disc.state_leaves(), prefix=DISC_PREFIX))
        out["diayn/intrinsic_returns"] = np.asarray(
            getattr(self, "_intrinsic_returns", np.zeros(self.config.n_envs)), np.float64)
        return out

    def load_state(self, arrays: dict[str, np.ndarray], meta: dict[str, Any]) -> None:
        super().load_state(arrays, meta)
        self.disc.load_state_leaves(arrays_to_leaves(arrays, prefix=DISC_PREFIX))
        self._intrinsic_returns = arrays["diayn/intrinsic_returns"].copy()


def grid_bonus(feats: np.ndarray, z: np.ndarray, n_skills: int, cell: float
               ) -> tuple[np.ndarray, np.ndarray]:
    """SNN4HRL's bonus log p̂(z | c) − log p(z) for positions ``feats (..., 2)`` (any number of
    coordinates) in cells of side ``cell``, with p̂(z | c) = n(c, z) / n(c) counted over the
    given visits themselves; also whether z is the cell's most visited skill."""
    flat = np.floor(feats.reshape(-1, feats.shape[-1]) / cell).astype(np.int64)
    zf = np.asarray(z).reshape(-1)
    _, cell_id = np.unique(flat, axis=0, return_inverse=True)
    cell_id = cell_id.reshape(-1)
    counts = np.zeros((cell_id.max() + 1, n_skills))
    np.add.at(counts, (cell_id, zf), 1.0)
    p = counts[cell_id, zf] / counts[cell_id].sum(axis=1)
    correct = counts[cell_id].argmax(axis=1) == zf
    shape = np.shape(z)
    return (np.log(p) + np.log(n_skills)).reshape(shape), correct.reshape(shape)
