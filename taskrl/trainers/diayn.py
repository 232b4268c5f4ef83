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

Approximation: at a time-limit truncation where the commitment count also ends, the agent
bootstraps with the manager's mixture E_z b(s', z) instead of b(s', z_t) (HiPPO's own rule; the
skill would go on under DIAYN): about one truncation in p̄.

Evaluation: every skill in turn for ``eval_episodes`` episodes each (deterministic mean action)
on the training env; ``eval_return`` is the mean intrinsic return per episode, also logged:
``eval_disc_accuracy`` (how often q's argmax names the skill on the visited states; chance is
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
from taskrl.rollout.episodes import EVAL_SEED, run_episodes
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

    def collect_rollout(self) -> tuple[dict[str, np.ndarray], list[float]]:
        """``rollout_length`` steps with one skill per episode; rewards are DIAYN's."""
        cfg = self.config
        buf: dict[str, list] = {k: [] for k in _ROLLOUT_KEYS}
        finished: list[float] = []
        results, next_feats, env_rewards = [], [], []
        no_decision = np.zeros(cfg.n_envs, bool)
        for _ in range(cfg.rollout_length):
            step = self.next_step
            z, actions, skill_lp, manager_lp, values = self.agent.act(
                self.obs, step.time_remaining, no_decision, self.z, self.rng)
            res = self.sampler.step(actions, self.act_low, self.act_high)
            results.append(res)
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
        rollout["rewards"], correct = self.disc.reward(feats, rollout["z"])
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
        intrinsic, correct = [], []
        for k, t in enumerate(ep.transitions):
            z = np.full(len(t["next_obs"]), k % cfg.n_skills, np.int32)
            r, c = self.disc.reward(self.features(t["next_obs"]), z)
            intrinsic.append(float(r.sum()))
            correct.append(float(c.mean()))
        return {"eval_return": float(np.mean(intrinsic)), "eval_returns": intrinsic,
                "eval_disc_accuracy": float(np.mean(correct)),
                "eval_env_return": float(np.mean(ep.returns))}

    def evaluate(self) -> dict[str, Any]:
        return self.evaluate_skills(self.eval_env, self.config.eval_episodes, seed=EVAL_SEED)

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
