"""Flat PPO on plain gymnasium MuJoCo envs with the standard MuJoCo PPO settings (issue 9).

The thesis settings (γ 0.999, λ 1, lr 3e-3, clip 0.1, a 256-64 policy with a 32-32 value net
on raw returns; docs/originals.md "HiPPO") stay the :class:`~taskrl.config.PPOConfig` defaults and
the settings of the HiPPO / Gather / Block presets (:mod:`taskrl.presets.hippo_fig2_3`). The
``ppo-<env>`` presets here use, instead, the defaults of Stable-Baselines3's PPO
(``stable_baselines3/ppo/ppo.py``, v2.7: ``learning_rate=3e-4, n_steps=2048, batch_size=64,
n_epochs=10, gamma=0.99, gae_lambda=0.95, clip_range=0.2, clip_range_vf=None,
normalize_advantage=True`` (within each minibatch), ``ent_coef=0.0, vf_coef=0.5,
max_grad_norm=0.5``; ``MlpPolicy``:
separate 64-64 tanh policy and value nets, orthogonal init, initial log-std 0, Adam ε 1e-5
from ``ActorCriticPolicy``), which CleanRL's ``ppo_continuous_action.py`` shares (2048-step
rollouts cut into 32 minibatches of 64), plus a running observation normaliser clipped to ±10
as CleanRL's wrappers and the rl-zoo's ``normalize: true`` MuJoCo entries apply. Left out:
CleanRL's learning-rate annealing and both libraries' optional reward normalisation
(``VecNormalize(norm_reward=True)`` / ``NormalizeReward``), which have no field here.

SB3's ``vf_coef`` multiplies ``F.mse_loss`` = E[(V − R)²], taskrl's ``value_coef`` the
½ E[(V − R)²] of :func:`taskrl.agents.ppo.losses.value_loss`, so SB3's ``vf_coef=0.5`` is
``value_coef=1.0`` here (the weight matters: both nets share one global-norm gradient clip).

One env (``n_envs=1``, as SB3 and CleanRL run MuJoCo), gymnasium ``-v5`` ids with their own
time limit (1000 steps), deterministic evaluation over 5 episodes.
"""

from __future__ import annotations

from dataclasses import replace

from taskrl.config import PPOConfig, RunConfig

MUJOCO_PPO = PPOConfig(
    n_envs=1, rollout_length=2048, minibatch_size=64, n_epochs=10,
    gamma=0.99, gae_lambda=0.95, lr=3e-4, adam_eps=1e-5, clip_eps=0.2, value_clip=None,
    policy_hidden=(64, 64), value_hidden=(64, 64), ortho_init=True, init_log_std=0.0,
    scale_advantages=True, minibatch_advantage_norm=True, entropy_coef=0.0, value_coef=1.0,
    max_grad_norm=0.5,
    normalize_obs=True, obs_clip=10.0, eval_episodes=5,
)
"""The shared settings of every ``ppo-<gym-env>`` preset (module docstring)."""

#: preset key → (gymnasium id, total env steps); 1M for the locomotion tasks as in the
#: rl-zoo's MuJoCo entries and the PPO paper's MuJoCo benchmark, less for the pendulum.
GYM_ENVS: dict[str, tuple[str, int]] = {
    "invertedpendulum": ("InvertedPendulum-v5", 100_000),
    "hopper": ("Hopper-v5", 1_000_000),
    "halfcheetah": ("HalfCheetah-v5", 1_000_000),
    "walker2d": ("Walker2d-v5", 1_000_000),
    "ant": ("Ant-v5", 1_000_000),
}


DISCRETE_PPO: dict[str, tuple[str, int, dict]] = {
    # rl-zoo3's ppo.yml entries, without its linear learning-rate / clip schedules (no field
    # here; the initial values kept); SB3 gets the same settings in benchmarks/parity.py.
    "cartpole": ("CartPole-v1", 100_000, {
        "n_envs": 8, "rollout_length": 32, "minibatch_size": 256, "n_epochs": 20, "gamma": 0.98,
        "gae_lambda": 0.8, "lr": 1e-3, "normalize_obs": False}),
    "acrobot": ("Acrobot-v1", 300_000, {
        "n_envs": 16, "rollout_length": 256, "minibatch_size": 64, "n_epochs": 4, "gamma": 0.99,
        "gae_lambda": 0.94, "lr": 3e-4, "normalize_obs": True}),
}
"""Discrete-action presets: key → (gymnasium id, env steps, settings over MUJOCO_PPO); the
categorical policy of :class:`~taskrl.agents.ppo.agent.PPOAgent`."""


def presets() -> dict[str, tuple[RunConfig, str]]:
    out: dict[str, tuple[RunConfig, str]] = {}
    for key, (env, steps, settings) in DISCRETE_PPO.items():
        name = f"ppo-{key}"
        every = steps // 20
        out[name] = (
            replace(MUJOCO_PPO, preset=name, env=env, total_steps=steps, eval_every=every,
                    checkpoint_every=5 * every, **settings),
            (f"flat PPO on {env} (discrete actions, categorical policy), rl-zoo settings, "
            f"{steps // 1000}k env steps"),
        )
    for key, (env, steps) in GYM_ENVS.items():
        name = f"ppo-{key}"
        every = 10_240 if steps <= 100_000 else 20_480
        out[name] = (
            replace(MUJOCO_PPO, preset=name, env=env, total_steps=steps, eval_every=every,
                    checkpoint_every=5 * every),
            (f"flat PPO on {env}, standard MuJoCo PPO settings (SB3 / CleanRL defaults), "
             f"{steps // 1000}k env steps"),
        )
    return out
