"""Thesis 001 Fig 2.5–2.7 (HiPPO chapter, §2.6): pretrained skills, fine-tuning vs fixed skills,
MLSH, Option-Critic and HIRO on Snake Gather, Ant Gather, Hopper Block and HalfCheetah Block.

* ``diayn-<env>``: DIAYN pre-training of 6 skills in the wall-free variant of the env
  (``walls=false``; Gather also without objects), as the thesis trains its Block skills.
* ``snn-snakegather`` / ``snn-antgather``: SNN4HRL skills (Florensa et al. 2017), as the thesis
  takes its Gather skills: 6 skills in the wall-free, object-free Gather with the position
  appended (``com_obs=true``), the mutual-information bonus on a grid of centre-of-mass cells
  (``mi_bonus=grid``, cells of :data:`SNN_GRID_CELL`, weight :data:`SNN_MI_COEF`) plus the proxy
  reward of the centre of mass's speed (``speed_reward_coef`` = 1 / dt: units per second).
* ``hippo-finetune-<env>`` (Fig 2.6): HiPPO fine-tunes the pretrained skills — the newest
  ``runs/diayn-<env>`` (Block) or ``runs/snn-<env>`` (Gather) run of the same seed
  (``skills_from``; override it with a run dir) — on the env with the centre-of-mass velocity
  penalty (``com_velocity_penalty``);
  ``hippo-fixedskills-<env>``: the same with ``train_skills=false`` (a manager trained with PPO
  over fixed skills).
* ``mlsh-<env>`` (Fig 2.5): HiPPO's networks under MLSH's schedule (``schedule=mlsh``: a new
  env configuration and manager every 60 iterations, 20 manager-only, 40 joint);
  ``mlsh-finetune-<env>`` (Fig 2.6) the same from the DIAYN skills with the penalty.
* ``oc-<env>`` (Fig 2.5): Option-Critic (Bacon et al. 2017) with 6 options, n-step returns
  over 32-step rollouts of the same number of envs and the same env-step budget.
* ``hiro-<env>`` (Fig 2.5, 2.7 "with (x, y)"): HIRO with TD3 at both levels, goals every 10
  steps in the ground-truth position the env appends (``com_obs=true``; Block: the centre of
  mass's (x, z)), off-policy correction; ``hiro-noxy-<env>`` (Fig 2.7 "without"): goals in the
  robot's joint positions and orientation (:data:`HIRO_GOAL_DIMS`), the env without position.
  Full budget: :data:`HIRO_STEPS` env steps (HIRO's Ant Gather), one env, one update per step.

Budgets: the ``hippo-*`` presets' (:mod:`taskrl.presets.hippo_fig2_3`; ``-quick``: 8 envs × 256
steps per iteration, 200k env steps, learning rate ``QUICK_LR`` for the PPO-based ones).
DIAYN's pre-training budget is not in the thesis: 500 iterations of the env's batch
(``-quick``: 200k env steps). The penalty coefficient is not in the
thesis either: :data:`VELOCITY_PENALTY` per unit of centre-of-mass speed per step.
"""

from __future__ import annotations

from dataclasses import replace

from taskrl.config import DIAYNConfig, HiPPOConfig, HIROConfig, OptionCriticConfig, RunConfig
from taskrl.presets.hippo_fig2_3 import ENVS, QUICK_GATHER_STEPS, QUICK_LR

VELOCITY_PENALTY = 1e-3
"""Reward lost per unit of centre-of-mass speed per step in the Fig 2.6 envs (our choice)."""

HIRO_STEPS = 10_000_000
"""HIRO's full budget in env steps (its Ant Gather runs)."""

HIRO_GOAL_DIMS = {"SnakeGather": 5, "AntGather": 13, "HopperBlock": 5, "HalfCheetahBlock": 8}
"""``hiro-noxy-*`` goal space: the leading robot-observation entries that are positions (qpos
without x, y: Snake heading + 4 joints; Ant z, orientation, 8 joints; Hopper z, angles;
HalfCheetah z, angles)."""

SNN_GRID_CELL = 1.0
"""Side of the SNN bonus' centre-of-mass cells (our choice; the Gather objects sit 2 apart)."""

SNN_MI_COEF = 0.5
"""Weight of the SNN mutual-information bonus against the speed reward (our choice)."""

SNN_SPEED_COEF = {"SnakeGather": 25.0, "AntGather": 20.0}
"""1 / dt of each Gather robot (Snake: 4 × 0.01 s, Ant: 5 × 0.01 s): the proxy reward in units
per second."""

DIAYN_ITERATIONS = 500
"""Iterations of DIAYN pre-training at the full budget (our choice)."""


def _env(base: str, horizon: int | None, **options: object) -> str:
    opts = dict(options)
    if horizon is not None:
        opts["max_episode_steps" if "Gather" in base else "horizon"] = horizon
    text = ",".join(f"{k}={str(v).lower() if isinstance(v, bool) else v}"
                    for k, v in opts.items())
    return f"{base}:{text}" if text else base


def wall_free(base: str, horizon: int | None) -> str:
    """The wall-free pre-training variant of ``base`` (Gather: no objects either)."""
    extra = {"n_apples": 0, "n_bombs": 0} if "Gather" in base else {}
    return _env(base, horizon, walls=False, **extra)


def penalised(base: str, horizon: int | None) -> str:
    """``base`` with the Fig 2.6 centre-of-mass velocity penalty."""
    return _env(base, horizon, com_velocity_penalty=VELOCITY_PENALTY)


def presets() -> dict[str, tuple[RunConfig, str]]:
    out: dict[str, tuple[RunConfig, str]] = {}

    def add(cfg: RunConfig, what: str) -> None:
        out[cfg.preset] = (cfg, what)

    for key, (env, n_envs, horizon, iters) in ENVS.items():
        budgets = {
            "": {"n_envs": n_envs, "rollout_length": horizon,
                 "total_steps": n_envs * horizon * iters, "eval_every": n_envs * horizon * 20,
                 "checkpoint_every": n_envs * horizon * 10},
            "-quick": {"n_envs": 8, "rollout_length": 256, "total_steps": 200_000,
                       "eval_every": 20_480, "checkpoint_every": 40_960, "lr": QUICK_LR},
        }
        for suffix, budget in budgets.items():
            quick = suffix == "-quick"
            h = (QUICK_GATHER_STEPS if "Gather" in env else None) if quick else horizon
            what = "200k env steps" if quick else "original budget"
            diayn = f"diayn-{key}{suffix}"
            diayn_budget = budget if quick else {
                **budget, "total_steps": n_envs * horizon * DIAYN_ITERATIONS}
            length = "200k env steps" if quick else f"{DIAYN_ITERATIONS} iterations"
            add(DIAYNConfig(preset=diayn, env=wall_free(env, h), **diayn_budget),
                f"DIAYN: 6 skills for {env} in its wall-free variant ({length})")
            source = diayn
            if "Gather" in env:
                source = f"snn-{key}{suffix}"
                add(DIAYNConfig(preset=source, env=wall_free(env, h) + ",com_obs=true",
                                disc_input="com", mi_bonus="grid", grid_cell=SNN_GRID_CELL,
                                mi_coef=SNN_MI_COEF, speed_reward_coef=SNN_SPEED_COEF[env],
                                **diayn_budget),
                    f"SNN4HRL: 6 skills for {env}, grid MI bonus + speed, wall-free ({length})")
            fine = HiPPOConfig(preset=f"hippo-finetune-{key}{suffix}", env=penalised(env, h),
                               skills_from=f"runs/{source}", **budget)
            add(fine, f"Fig 2.6: HiPPO fine-tunes the {source} skills on {env} with the "
                      f"velocity penalty, {what}")
            add(replace(fine, preset=f"hippo-fixedskills-{key}{suffix}", train_skills=False),
                f"Fig 2.6: PPO manager over the fixed {source} skills on {env} with the velocity "
                f"penalty, {what}")
            add(HiPPOConfig(preset=f"mlsh-{key}{suffix}", env=_env(env, h), schedule="mlsh",
                            **budget),
                f"Fig 2.5: MLSH schedule (60 / 20 warm-up / 40 joint) on {env}, {what}")
            add(replace(fine, preset=f"mlsh-finetune-{key}{suffix}", schedule="mlsh"),
                f"Fig 2.6: MLSH schedule from the {source} skills on {env} with the velocity "
                f"penalty, {what}")
            # Option-Critic keeps its own learning rate; full budget: 32-step rollouts
            oc_budget = {k: v for k, v in budget.items() if k != "lr"}
            if not quick:
                oc_budget["rollout_length"] = 32
            add(OptionCriticConfig(preset=f"oc-{key}{suffix}", env=_env(env, h), **oc_budget),
                f"Fig 2.5: Option-Critic, 6 options, on {env}, {what}")
            hiro_budget = {"total_steps": 200_000 if quick else HIRO_STEPS,
                           "eval_every": 20_000 if quick else 200_000,
                           "checkpoint_every": 40_000 if quick else 500_000}
            hiro = HIROConfig(preset=f"hiro-{key}{suffix}", env=_env(env, h, com_obs=True),
                              goal_space="com", **hiro_budget)
            add(hiro, f"Fig 2.7: HIRO (TD3) with the ground-truth position as goal space on "
                      f"{env}, {'200k env steps' if quick else '10M env steps'}")
            add(replace(hiro, preset=f"hiro-noxy-{key}{suffix}", env=_env(env, h),
                        goal_space="robot", goal_dim=HIRO_GOAL_DIMS[env], goal_scale=1.0),
                f"Fig 2.7: HIRO (TD3) without the position (goals in joint positions) on "
                f"{env}, {'200k env steps' if quick else '10M env steps'}")
    return out
