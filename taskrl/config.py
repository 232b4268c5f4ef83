"""Frozen, typed run configuration; ``key=value`` overrides with validation.

A preset is a config instance (one :class:`RunConfig` subclass per algorithm) registered in
:mod:`taskrl.presets`.
"""

from __future__ import annotations

import dataclasses
import math
import typing
from dataclasses import dataclass, fields
from typing import Any

from taskrl.agents.hippo.hyperparams import HiPPOHyperparams
from taskrl.agents.option_critic.hyperparams import OptionCriticHyperparams
from taskrl.agents.ppo.hyperparams import PPOHyperparams
from taskrl.agents.sac.hyperparams import SACHyperparams
from taskrl.agents.td3.hyperparams import TD3Hyperparams
from taskrl.agents.vmpo.hyperparams import VMPOHyperparams
from taskrl.errors import TaskRLError


@dataclass(frozen=True)
class RunConfig:
    """Fields every algorithm's config shares: identity, budget and schedule of a run."""

    preset: str = "custom"
    """Name of the preset this config came from (informational)."""
    algo: str = "hindsight"
    """Algorithm: ``hindsight`` (an off-policy agent with a relabeler), ``ppo``, ``hippo``,
    ``vmpo``."""
    seed: int = 0
    """Seed of every random number generator of the run."""
    total_steps: int = 20_000
    """Environment steps to train for."""
    eval_every: int = 1000
    """Evaluate the deterministic policy every this many env steps."""
    checkpoint_every: int = 2000
    """Write a checkpoint every this many env steps (and at the end)."""
    keep_checkpoints: int = 2
    """How many most recent checkpoints to keep."""

    def validate(self) -> RunConfig:
        """Check every field's type and range (:func:`check_fields`, NaN and inf included) and
        that ``algo`` names this config's class; raises :class:`TaskRLError` with what to
        change. Subclasses add their cross-field checks after calling this."""
        check_fields(self)
        target = CONFIG_TYPES.get(self.algo)
        if target is None or not isinstance(self, target):
            mine = [a for a, c in CONFIG_TYPES.items() if isinstance(self, c)]
            raise TaskRLError(
                f"algo={self.algo!r} does not fit this config ({type(self).__name__}, algo "
                f"{'/'.join(mine) or '?'}); pick a preset of that algorithm instead "
                "(taskrl list)")
        return self

    def _check_positive(self, *names: str, allow_zero: bool = False) -> None:
        for name in names:
            value = getattr(self, name)
            if not (value > 0 or (allow_zero and value == 0)):
                raise TaskRLError(f"{name} must be {'>=' if allow_zero else '>'} 0, got {value}")

    def to_dict(self) -> dict[str, Any]:
        """Every field (tuples as lists), the shared run fields first."""
        shared = {f.name for f in fields(RunConfig)}
        ordered = sorted(fields(self), key=lambda f: f.name not in shared)
        return {f.name: (list(v) if isinstance(v := getattr(self, f.name), tuple) else v)
                for f in ordered}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> RunConfig:
        """Rebuild a config (of the class named by ``d["algo"]``) from :meth:`to_dict` output."""
        if not isinstance(d, dict):
            raise TaskRLError(f"a config must be a mapping of key: value, got a "
                              f"{type(d).__name__}")
        d = dict(d)
        if d.get("algo", "gh_sac") == "gh_sac":  # run directories written before the rename
            d["algo"] = "hindsight"
        target = CONFIG_TYPES.get(d["algo"]) if isinstance(d["algo"], str) else None
        if target is None:
            raise TaskRLError(f"unknown algo {d.get('algo')!r}; valid: {', '.join(CONFIG_TYPES)}")
        hints = typing.get_type_hints(target)
        unknown = {str(k) for k in d} - set(hints)
        if unknown:
            raise TaskRLError(
                f"unknown config key(s) {sorted(unknown)}; valid: {', '.join(sorted(hints))}"
            )
        values = {k: tuple(v) if typing.get_origin(hints[k]) is tuple and isinstance(v, list)
                  else v for k, v in d.items()}
        return target(**values)


@dataclass(frozen=True)
class GHConfig(RunConfig, SACHyperparams, TD3Hyperparams):
    """Generalized Hindsight: an off-policy agent with a relabeler (thesis 001, Algorithm 3).

    The agent's settings are the fields of :class:`~taskrl.agents.sac.hyperparams.SACHyperparams`
    and :class:`~taskrl.agents.td3.hyperparams.TD3Hyperparams` (the shared ones —
    ``hidden``, ``gamma``, ``tau``, ``lr`` — from
    :class:`~taskrl.agents.offpolicy.OffPolicyHyperparams`), inherited with their docstrings;
    the agent named by ``agent`` reads its own."""

    env: str = "PointReacher"
    """Task family (``taskrl list``: the relabelable ones) or a gymnasium id (a one-task
    family, relabeler ``none``), with options ``Name:key=value``."""
    agent: str = "sac"
    """Off-policy agent: sac | td3 (``taskrl list``)."""
    relabeler: str = "air"
    """none | random | her | max_reward | advantage | air (``taskrl list``)."""
    n_candidates: int = 100
    """K: candidate tasks per trajectory for air/advantage/max_reward."""
    own_candidate: bool = False
    """Whether the trajectory's own z is one of the K candidates. Off by default: thesis 001
    Algorithm 4 line 2 (and Algorithm 5 line 1) draws all K candidates v_j ~ T. The original
    code puts the own z first (docs/originals.md); ``own_candidate=true`` reproduces it, and every
    Generalized Hindsight result recorded before this field existed used it."""
    store_own_once: bool = False
    """Whether a relabeled copy whose task is the trajectory's own z is left out (the original
    is stored anyway), so the trajectory is not stored twice under one task: the original
    code's ``add_path`` (its advantage and random relabeling, with ``own_candidate``); its AIR
    path stores both copies. Off by default: thesis 001 Algorithm 3 stores every copy."""
    cache_size: int = 500
    """N: number of most recent trajectories AIR compares against."""
    n_relabels: int = 1
    """m: relabeled copies stored per trajectory (besides the original)."""
    steps_per_loop: int = 20
    """Env steps collected per train loop (rounded up to whole episodes)."""
    updates_per_loop: int = 100
    """Gradient steps of the agent per train loop."""
    batch_size: int = 256
    """Minibatch size of each update."""
    replay_size: int = 2000
    """Replay capacity in transitions (original and relabeled copies together)."""
    warmup_steps: int = 1000
    """Env steps collected before the first update."""
    eval_tasks: int = 0
    """Number of fixed evaluation tasks (one deterministic episode each, all in lockstep);
    0 = the family's default (25 for the point families, 5 episodes for a gymnasium env).
    The Fig 3.4 presets use 500 (docs/originals.md: the point envs were evaluated on random
    tasks; 25 are too few to rank strategies, issue 15)."""
    hidden: tuple[int, ...] = (300, 300, 300)
    """Default of this config: the PointReacher SAC widths (docs/originals.md)."""
    gamma: float = 0.97
    """Default of this config: PointReacher's γ (docs/originals.md)."""

    def validate(self) -> GHConfig:
        from taskrl.registry import AGENTS, RELABELERS
        from taskrl.tasks.registry import check_env_name, family_alias, is_registered, relabelable

        super().validate()
        check_env_name(self.env)
        env = family_alias(self.env)  # FetchReach-v4 → FetchReachGoal
        if self.agent not in AGENTS:
            raise TaskRLError(f"agent={self.agent!r} is unknown; valid: {', '.join(AGENTS)}")
        if self.relabeler not in RELABELERS:
            raise TaskRLError(
                f"relabeler={self.relabeler!r} is unknown; valid: {', '.join(RELABELERS)}"
            )
        if is_registered(env) and not relabelable(env):
            raise TaskRLError(f"env={self.env!r} has no batched task reward, so the hindsight "
                              "trainer cannot use it (taskrl list: relabelable families)")
        if not is_registered(env) and self.relabeler != "none":
            raise TaskRLError(f"env={self.env!r} is a gymnasium env (one task, its own reward): "
                              "only relabeler=none applies")
        if self.rlkit_init and self.torch_init:
            raise TaskRLError("rlkit_init and torch_init are both true; set one of them")
        return self


@dataclass(frozen=True)
class VMPOConfig(RunConfig, VMPOHyperparams):
    """V-MPO with a memory core and PopArt; replay ratio (thesis 003, Algorithms 1-2).

    The agent's settings (lr, multiplier_lr, γ, T_target, B, n, initial multipliers, ε bounds,
    top fraction, replay ratio, PopArt) are the fields of
    :class:`taskrl.agents.vmpo.hyperparams.VMPOHyperparams`, inherited with their docstrings;
    the fields here are the network's, the sampler's and the evaluation's."""

    algo: str = "vmpo"
    env: str = "Ant-v5"
    """A gymnasium env id (e.g. ``Ant-v5``), ``CueRecall[:length]`` (memory sanity task) or
    Meta-World instruction episodes ``ML10:mode=demo,n_trials=3`` / ``ML45:...`` (thesis 003
    §4.2; options are ``InstructionEpisodeEnv``'s; training always uses ``split=train``)."""
    core: str = "mlp"
    """Memory core: gtrxl | gru | mlp."""
    d_model: int = 256
    """Core feature width (GTrXL d_model, GRU width, MLP layer width)."""
    core_layers: int = 2
    """Layers of the core (GTrXL layers or MLP layers; unused by the GRU)."""
    num_heads: int = 4
    """GTrXL attention heads."""
    memory_len: int = 64
    """GTrXL memory length M."""
    input_layer_norm: bool = False
    """LayerNorm over each observation's features before the core (thesis 003 appendix C, on
    ML10: dense rewards in the observation can become huge); off in the Gym setting of
    appendix B.1 (Song et al. 2019: a plain MLP), where it would erase the state's scale."""
    n_envs: int = 16
    """Environments stepped together by the sampler (one process, batched action selection)."""
    tanh_mean: bool = False
    """Squash the policy mean with tanh (App. C does, for Meta-World)."""
    eval_episodes: int = 2
    """Episodes per evaluation: of the deterministic (mean) policy on ordinary envs; on
    Meta-World instruction envs per split (train, and test with ``eval_test_split``), played in
    lockstep, episode k on class k mod C (a fixed goal), the policy per ``eval_deterministic``."""
    bind_tasks: bool = False
    """Meta-World: bind sampler env i to train class i mod C (``n_envs`` must be a multiple of
    the C train classes), so each env builds one class's MuJoCo envs instead of all of them;
    the class distribution equals uniform sampling per episode. False: every env samples a
    class per episode (and eventually holds all C classes' envs: ≈ 10 MB each)."""
    eval_test_split: bool = True
    """Meta-World: also evaluate on the test split's classes (a second env with ``split=test``)."""
    eval_deterministic: bool = False
    """Meta-World: evaluate the policy mean instead of sampling π (the thesis evaluates the
    stochastic policy it trains with; a seeded RNG per evaluation keeps it reproducible)."""
    concurrent_learner: bool = False
    """Run the learner steps in a second thread while the sampler collects (one loop of lag:
    batches are drawn before the new segments arrive). Deterministic either way."""
    sampler_workers: int = 0
    """Worker processes stepping the sampler's envs (0: in this process); the same
    trajectories for any count (:class:`~taskrl.rollout.sampler.SharedMemorySampler`)."""

    def validate(self) -> VMPOConfig:
        from taskrl.tasks.registry import check_env_name

        super().validate()  # types and ranges of every field (check_fields)
        check_env_name(self.env)
        if self.core not in ("gtrxl", "gru", "mlp"):
            raise TaskRLError(f"core={self.core!r} is unknown; valid: gtrxl, gru, mlp")
        if self.core == "gtrxl" and self.d_model % self.num_heads:
            raise TaskRLError(f"d_model={self.d_model} must be a multiple of num_heads={self.num_heads}")
        if self.separate_value_torso and self.core != "mlp":
            raise TaskRLError(f"separate_value_torso=true needs core=mlp (core={self.core} keeps "
                              "one memory state for both heads); set core=mlp or drop it")
        if self.batch_size % self.learner_microbatches:
            raise TaskRLError(f"learner_microbatches={self.learner_microbatches} must divide "
                              f"batch_size={self.batch_size}")
        return self


@dataclass(frozen=True)
class PPOConfig(RunConfig, PPOHyperparams):
    """Flat PPO, optionally with action repeat (thesis 001 §2.6 baselines; ORIGINALS "HiPPO").

    The agent's settings (network widths, γ, λ, clip, lr, epochs, ...) are the fields of
    :class:`taskrl.agents.ppo.hyperparams.PPOHyperparams`, inherited with their docstrings."""

    algo: str = "ppo"
    env: str = "SnakeGather"
    """Env name (see ``taskrl.tasks.registry``), e.g. ``SnakeGather:max_episode_steps=500``."""
    n_envs: int = 8
    """Environments stepped together (one batched action selection per step)."""
    rollout_length: int = 256
    """T: steps per env per iteration (batch = n_envs × rollout_length)."""
    action_repeat: int = 1
    """Repeat each action this many env steps, summing rewards (1 = plain PPO)."""
    eval_episodes: int = 2
    """Episodes of the deterministic (mean) policy per evaluation."""
    sampler_workers: int = 0
    """Worker processes stepping the envs (shared-memory sampler, ``taskrl.rollout.sampler``);
    0 = step all envs in the trainer's own process."""

    def validate(self) -> PPOConfig:
        from taskrl.tasks.registry import check_env_name

        super().validate()  # types and ranges of every field (check_fields)
        check_env_name(self.env)
        if self.n_envs * self.rollout_length < self.n_minibatches:
            raise TaskRLError("n_envs * rollout_length must be >= n_minibatches")
        if self.minibatch_size is not None and not (
                0 < self.minibatch_size <= self.n_envs * self.rollout_length):
            raise TaskRLError(f"minibatch_size={self.minibatch_size} must be in 1.."
                              f"{self.n_envs * self.rollout_length} (n_envs * rollout_length) "
                              "or none")
        return self


@dataclass(frozen=True)
class HiPPOConfig(RunConfig, HiPPOHyperparams):
    """HiPPO / HierVPG (thesis 001 §2.5, Algorithms 1–2; ORIGINALS "HiPPO").

    The agent's settings (n_skills, p_min / p_max, latent_baseline, objective, widths, γ, clip,
    lr, epochs, train_skills / train_manager, ...) are the fields of
    :class:`taskrl.agents.hippo.hyperparams.HiPPOHyperparams`, inherited with their
    docstrings."""

    algo: str = "hippo"
    env: str = "SnakeGather"
    """Env name (see ``taskrl.tasks.registry``); its first ``robot_obs_dim`` observation
    entries are the robot-only part the skills see."""
    n_envs: int = 8
    """Environments stepped together (one batched action selection per step)."""
    rollout_length: int = 256
    """T: steps per env per iteration (batch = n_envs × rollout_length)."""
    skills_from: str = ""
    """Run directory of a HiPPO run whose latest checkpoint's skills initialise this run's
    (pretrained skills); empty = random init."""
    robot_obs_dim: int = 0
    """Robot-only observation size; 0 = the env's ``robot_obs_dim`` attribute."""
    eval_episodes: int = 2
    """Episodes of the deterministic hierarchy (argmax skill, mean action) per evaluation."""
    sampler_workers: int = 0
    """Worker processes stepping the envs (``taskrl.rollout.sampler``); 0 = in-process."""
    schedule: str = "hippo"
    """``hippo`` (manager and skills trained together every iteration) or ``mlsh`` (thesis 001
    §2.6's MLSH comparison: every ``mlsh_period`` iterations a new fixed env configuration and
    a re-initialised manager, the first ``mlsh_warmup`` iterations of each period manager-only,
    the rest joint; :mod:`taskrl.trainers.hippo`)."""
    mlsh_period: int = 60
    """MLSH: iterations per env configuration (thesis 001: 60, from MLSH's Ant Twowalk)."""
    mlsh_warmup: int = 20
    """MLSH: manager-only iterations at the start of each period (thesis 001: 20; then 40
    joint)."""

    def validate(self) -> HiPPOConfig:
        from taskrl.tasks.registry import check_env_name

        super().validate()  # types and ranges of every field (check_fields)
        check_env_name(self.env)
        if self.p_min > self.p_max:
            raise TaskRLError(f"need p_min <= p_max, got p_min={self.p_min} p_max={self.p_max}")
        if self.objective not in ("hippo", "hiervpg"):
            raise TaskRLError(f"objective={self.objective!r} is unknown; valid: hippo, hiervpg")
        if self.n_envs * self.rollout_length < self.n_minibatches:
            raise TaskRLError("n_envs * rollout_length must be >= n_minibatches")
        if self.schedule not in ("hippo", "mlsh"):
            raise TaskRLError(f"schedule={self.schedule!r} is unknown; valid: hippo, mlsh")
        if self.schedule == "mlsh" and self.mlsh_warmup >= self.mlsh_period:
            raise TaskRLError(f"need mlsh_warmup < mlsh_period, got {self.mlsh_warmup} and "
                              f"{self.mlsh_period}")
        return self


@dataclass(frozen=True)
class DIAYNConfig(RunConfig, HiPPOHyperparams):
    """DIAYN skill pre-training (Eysenbach et al. 2019; thesis 001 §2.6 trains the Block skills
    with it): one skill z ~ p(z) = uniform per episode, the skill network of HiPPO trained with
    HiPPO's PPO update on the intrinsic reward log q(z|s') − log p(z), a discriminator q(z|s)
    on the robot's state trained by cross-entropy (:mod:`taskrl.trainers.diayn`). A HiPPO run
    loads the skills with ``skills_from=<this run dir>``. The agent's settings are HiPPO's
    (:class:`taskrl.agents.hippo.hyperparams.HiPPOHyperparams`); its manager never acts."""

    algo: str = "diayn"
    env: str = "SnakeGather:walls=false,n_apples=0,n_bombs=0"
    """Env name; the wall-free variant of the target env (same robot)."""
    n_envs: int = 8
    """Environments stepped together (one batched action selection per step)."""
    rollout_length: int = 256
    """T: steps per env per iteration (batch = n_envs × rollout_length)."""
    skills_from: str = ""
    """A HiPPO or DIAYN run (or ``runs/<preset>``) whose skills this run starts from (go on
    pre-training); empty = random init."""
    robot_obs_dim: int = 0
    """Robot-only observation size; 0 = the env's ``robot_obs_dim`` attribute."""
    eval_episodes: int = 1
    """Episodes of each skill (deterministic mean action) per evaluation."""
    sampler_workers: int = 0
    """Worker processes stepping the envs (``taskrl.rollout.sampler``); 0 = in-process."""
    train_manager: bool = False
    """Unused by DIAYN (no manager acts)."""
    disc_hidden: tuple[int, ...] = (64, 64)
    """Discriminator q(z|s) MLP widths (ReLU)."""
    disc_lr: float = 1e-3
    """Adam learning rate of the discriminator."""
    disc_updates: int = 16
    """Discriminator Adam steps per iteration (minibatches drawn from the iteration's states)."""
    disc_batch_size: int = 256
    """States per discriminator minibatch."""
    disc_input: str = "robot"
    """What q(z|s) sees: ``robot`` (the robot-only observation, the first ``robot_obs_dim``
    entries) or ``com`` (the last two entries: the ground-truth position an env appends with
    ``com_obs=true``, DIAYN's "x-y prior")."""
    mi_bonus: str = "discriminator"
    """``discriminator``: DIAYN's log q(z|s') − log p(z); ``grid``: SNN4HRL's (Florensa et al.
    2017) mutual-information bonus log p̂(z | cell(s')) − log p(z), p̂ the empirical skill
    distribution of the iteration's visits to each ``grid_cell``-sized cell of the
    ``disc_input`` coordinates (use ``disc_input=com``: the centre-of-mass grid)."""
    mi_coef: float = 1.0
    """Weight α of the mutual-information bonus."""
    grid_cell: float = 1.0
    """``mi_bonus=grid``: side of the square cells."""
    speed_reward_coef: float = 0.0
    """Weight of SNN4HRL's proxy reward, the distance the ``disc_input`` coordinates move per
    step (with ``disc_input=com``: the centre of mass's speed × dt); 0 = pure skill discovery."""

    def validate(self) -> DIAYNConfig:
        from taskrl.tasks.registry import check_env_name

        super().validate()  # types and ranges of every field (check_fields)
        check_env_name(self.env)
        if self.p_min > self.p_max:
            raise TaskRLError(f"need p_min <= p_max, got p_min={self.p_min} p_max={self.p_max}")
        if self.objective not in ("hippo", "hiervpg"):
            raise TaskRLError(f"objective={self.objective!r} is unknown; valid: hippo, hiervpg")
        if self.n_envs * self.rollout_length < self.n_minibatches:
            raise TaskRLError("n_envs * rollout_length must be >= n_minibatches")
        if self.disc_input not in ("robot", "com"):
            raise TaskRLError(f"disc_input={self.disc_input!r} is unknown; valid: robot, com")
        if self.mi_bonus not in ("discriminator", "grid"):
            raise TaskRLError(f"mi_bonus={self.mi_bonus!r} is unknown; valid: discriminator, "
                              "grid")
        return self


@dataclass(frozen=True)
class OptionCriticConfig(RunConfig, OptionCriticHyperparams):
    """Option-Critic for continuous actions (Bacon et al. 2017), the thesis 001 §2.6 baseline
    (Fig 2.5 / 2.6); the agent's settings are the fields of
    :class:`taskrl.agents.option_critic.hyperparams.OptionCriticHyperparams`."""

    algo: str = "option_critic"
    env: str = "SnakeGather"
    """Env name (``taskrl.tasks.registry``)."""
    n_envs: int = 8
    """Environments stepped together (one batched action selection per step)."""
    rollout_length: int = 32
    """T: steps per env per update (the n of the n-step returns)."""
    eval_episodes: int = 2
    """Episodes of the deterministic agent per evaluation."""
    sampler_workers: int = 0
    """Worker processes stepping the envs (``taskrl.rollout.sampler``); 0 = in-process."""

    def validate(self) -> OptionCriticConfig:
        from taskrl.tasks.registry import check_env_name

        super().validate()
        check_env_name(self.env)
        if self.n_envs * self.rollout_length < self.n_minibatches:
            raise TaskRLError("n_envs * rollout_length must be >= n_minibatches")
        return self


@dataclass(frozen=True)
class HIROConfig(RunConfig, SACHyperparams, TD3Hyperparams):
    """HIRO (Nachum et al. 2018), the thesis 001 §2.6 baseline (Fig 2.5, 2.7): two off-policy
    agents (``agent``: td3 as in HIRO, or sac; their settings are the inherited fields, shared
    by both levels), goals every ``high_period`` steps in a goal space, off-policy goal
    correction (:mod:`taskrl.trainers.hiro`)."""

    algo: str = "hiro"
    env: str = "AntGather:com_obs=true"
    """Env name; ``goal_space=com`` needs the ground-truth position in the last two entries
    (Gather / Block / PointMass option ``com_obs=true``)."""
    agent: str = "td3"
    """Off-policy agent of both levels: td3 | sac."""
    goal_space: str = "com"
    """``com``: goals are changes of the last two observation entries (the ground-truth
    position, Fig 2.7 "with (x, y)"); ``robot``: of the first ``goal_dim`` robot-observation
    entries (no position: "without")."""
    goal_dim: int = 0
    """``goal_space=robot``: how many leading robot-observation entries (0 = all of them)."""
    goal_scale: float = 2.0
    """Goals lie in [−goal_scale, goal_scale] per coordinate (the high action × this)."""
    high_period: int = 10
    """c: steps between the higher level's goals (HIRO: 10)."""
    high_reward_scale: float = 0.1
    """The higher level's reward is this × the env reward summed over the c steps (HIRO: 0.1)."""
    low_reward_scale: float = 1.0
    """The lower level's reward is −this × ‖s + g − s'‖."""
    off_policy_correction: bool = True
    """Relabel the higher level's goals at training time (HIRO §3.3); False: keep them."""
    n_candidates: int = 10
    """Goal candidates of the correction: the original, s_{t+c} − s_t and 8 draws (HIRO)."""
    n_envs: int = 1
    """Environments stepped together."""
    steps_per_loop: int = 100
    """Env steps of every env per train loop."""
    updates_per_loop: int = 100
    """Lower-level gradient steps per loop (the higher level takes this ÷ c)."""
    batch_size: int = 100
    """Minibatch size of both levels (HIRO: 100)."""
    replay_size: int = 200_000
    """Lower-level transitions kept (the higher level keeps this ÷ c)."""
    warmup_steps: int = 5000
    """Env steps of uniformly random actions at both levels before any update."""
    hidden: tuple[int, ...] = (300, 300)
    """Widths of every network of both levels (HIRO: 300, 300)."""
    lr: float = 1e-3
    """Adam learning rate of both levels."""
    eval_episodes: int = 2
    """Episodes of the deterministic hierarchy per evaluation."""
    sampler_workers: int = 0
    """Worker processes stepping the envs (``taskrl.rollout.sampler``); 0 = in-process."""

    def validate(self) -> HIROConfig:
        from taskrl.registry import AGENTS
        from taskrl.tasks.registry import check_env_name

        super().validate()
        check_env_name(self.env)
        if self.agent not in AGENTS:
            raise TaskRLError(f"agent={self.agent!r} is unknown; valid: {', '.join(AGENTS)}")
        if self.goal_space not in ("com", "robot"):
            raise TaskRLError(f"goal_space={self.goal_space!r} is unknown; valid: com, robot")
        return self


def section(config: RunConfig, cls: type) -> Any:
    """An instance of the dataclass ``cls`` (e.g. an agent's hyperparameters) with every field
    taken from ``config``, which inherits them."""
    return cls(**{f.name: getattr(config, f.name) for f in fields(cls)})


CONFIG_TYPES: dict[str, type[RunConfig]] = {
    "hindsight": GHConfig, "vmpo": VMPOConfig, "ppo": PPOConfig, "hippo": HiPPOConfig,
    "diayn": DIAYNConfig, "option_critic": OptionCriticConfig, "hiro": HIROConfig,
}


@dataclass(frozen=True)
class Range:
    """The allowed values of a numeric field (of each entry, for a tuple of widths)."""

    low: float | None = None
    high: float | None = None
    low_open: bool = False
    high_open: bool = False

    def __contains__(self, v: float) -> bool:  # written so that NaN is never inside
        lo = self.low is None or (v > self.low if self.low_open else v >= self.low)
        hi = self.high is None or (v < self.high if self.high_open else v <= self.high)
        return bool(lo and hi)

    def __str__(self) -> str:
        if self.low is None and self.high is None:
            return "finite"
        def num(x: float) -> str:
            return str(int(x)) if float(x).is_integer() else f"{x:g}"

        if self.high is None:
            return f"{'>' if self.low_open else '>='} {num(self.low)}"
        return (f"in {'(' if self.low_open else '['}{num(self.low)}, {num(self.high)}"
                f"{')' if self.high_open else ']'}")


ANY = Range()
POSITIVE = Range(0, low_open=True)
NON_NEGATIVE = Range(0)
UNIT_OPEN_LOW = Range(0, 1, low_open=True)
UNIT = Range(0, 1)

FIELD_RANGES: dict[str, Range] = {
    # RunConfig
    "seed": Range(0, 2**32 - 1), "total_steps": POSITIVE, "eval_every": POSITIVE,
    "checkpoint_every": POSITIVE, "keep_checkpoints": POSITIVE,
    # shared by several configs
    "gamma": UNIT_OPEN_LOW, "lr": POSITIVE, "batch_size": POSITIVE, "n_envs": POSITIVE,
    "eval_episodes": POSITIVE, "sampler_workers": NON_NEGATIVE, "gae_lambda": UNIT,
    "clip_eps": POSITIVE, "n_epochs": POSITIVE, "n_minibatches": POSITIVE,
    "value_coef": NON_NEGATIVE, "init_log_std": ANY, "obs_clip": POSITIVE,
    "rollout_length": POSITIVE,
    # GHConfig, SAC, TD3
    "hidden": POSITIVE, "tau": UNIT_OPEN_LOW, "n_candidates": POSITIVE, "cache_size": POSITIVE,
    "n_relabels": NON_NEGATIVE, "steps_per_loop": POSITIVE, "updates_per_loop": NON_NEGATIVE,
    "replay_size": POSITIVE, "warmup_steps": NON_NEGATIVE, "init_alpha": POSITIVE,
    "tanh_logdet_eps": POSITIVE,
    "eval_tasks": NON_NEGATIVE,
    "target_entropy": ANY, "policy_noise": NON_NEGATIVE, "noise_clip": NON_NEGATIVE,
    "policy_delay": POSITIVE, "exploration_noise": NON_NEGATIVE,
    # VMPOConfig, V-MPO
    "multiplier_lr": POSITIVE, "t_target": POSITIVE, "segment_length": POSITIVE,
    "learner_microbatches": POSITIVE,
    "eta_init": POSITIVE, "alpha_mu_init": POSITIVE, "alpha_sigma_init": POSITIVE,
    "eps_eta": POSITIVE, "eps_alpha_mu": POSITIVE, "eps_alpha_sigma": POSITIVE,
    "top_fraction": UNIT_OPEN_LOW, "replay_ratio": Range(1), "popart_beta": UNIT_OPEN_LOW,
    "d_model": POSITIVE, "core_layers": POSITIVE, "num_heads": POSITIVE,
    "memory_len": POSITIVE, "init_std": POSITIVE,
    # PPOConfig, PPO
    "policy_hidden": POSITIVE, "value_hidden": POSITIVE, "adam_eps": POSITIVE,
    "minibatch_size": POSITIVE, "entropy_coef": NON_NEGATIVE, "value_clip": POSITIVE,
    "max_grad_norm": POSITIVE, "action_repeat": POSITIVE,
    # HiPPOConfig, HiPPO
    "n_skills": POSITIVE, "p_min": POSITIVE, "p_max": POSITIVE, "manager_hidden": POSITIVE,
    "skill_hidden": POSITIVE, "baseline_hidden": POSITIVE, "robot_obs_dim": NON_NEGATIVE,
    "mlsh_period": POSITIVE, "mlsh_warmup": NON_NEGATIVE,
    # DIAYNConfig
    "disc_hidden": POSITIVE, "disc_lr": POSITIVE, "disc_updates": POSITIVE,
    "disc_batch_size": POSITIVE, "mi_coef": NON_NEGATIVE, "grid_cell": POSITIVE,
    "speed_reward_coef": NON_NEGATIVE,
    # OptionCriticConfig
    "n_options": POSITIVE, "option_epsilon": UNIT, "termination_reg": NON_NEGATIVE,
    "termination_coef": NON_NEGATIVE,
    # HIROConfig
    "goal_dim": NON_NEGATIVE, "goal_scale": POSITIVE, "high_period": POSITIVE,
    "high_reward_scale": POSITIVE, "low_reward_scale": POSITIVE,
}
"""Range of every numeric field of every config, by field name (a name means the same thing
in every config). String and bool fields need none: their values are checked by type here
and by the config's ``validate`` (names of envs, agents, cores, ...).
``tests/test_robustness.py`` checks that every numeric field has an entry."""

_INT64 = 2**63


def _type_error(name: str, value: Any, hint: Any) -> str | None:
    """Why ``value`` is not of the declared type ``hint`` (None: it is)."""
    args = typing.get_args(hint)
    if type(None) in args and len(args) == 2:
        if value is None:
            return None
        hint = next(a for a in args if a is not type(None))
    if hint is bool:
        return None if isinstance(value, bool) else "true or false"
    if hint is int:
        ok = isinstance(value, int) and not isinstance(value, bool) and -_INT64 < value < _INT64
        return None if ok else "an integer"
    if hint is float:
        ok = isinstance(value, (int, float)) and not isinstance(value, bool)
        return None if ok and math.isfinite(value) else "a finite number"
    if hint is str:
        return None if isinstance(value, str) else "a string"
    if typing.get_origin(hint) is tuple:
        ok = isinstance(value, tuple) and len(value) > 0 and all(
            isinstance(x, int) and not isinstance(x, bool) and abs(x) < _INT64 for x in value)
        return None if ok else "one or more comma-separated integers (e.g. 64,64)"
    return None


def check_fields(config: RunConfig) -> None:
    """Validate every field of ``config`` by its declared type and its :data:`FIELD_RANGES`
    entry (NaN and inf are out of every range); the one place every config class checks its
    fields. Raises a one-line :class:`TaskRLError` naming the field, the value and the rule."""
    hints = typing.get_type_hints(type(config))
    values = vars(config)  # not getattr: recording configs (tests) count only real reads
    for f in fields(config):
        value, hint = values[f.name], hints[f.name]
        why = _type_error(f.name, value, hint)
        if why is None and value is not None and f.name in FIELD_RANGES:
            rng = FIELD_RANGES[f.name]
            entries = value if isinstance(value, tuple) else (value,)
            if not all(x in rng for x in entries):
                why = f"{rng}{' (each entry)' if isinstance(value, tuple) else ''}"
        if why is not None:
            optional = type(None) in typing.get_args(hint)
            shown = (",".join(map(str, value)) if isinstance(value, tuple) and value
                     else repr(value))
            raise TaskRLError(f"{f.name} must be {why}{' (or none)' if optional else ''}, "
                              f"got {shown}")


def _parse_value(name: str, raw: str, hint: Any) -> Any:
    """Parse a CLI string into the field's declared type, or raise a one-line error."""
    args = typing.get_args(hint)
    if type(None) in args and len(args) == 2:  # ``X | None``: "none" or an X
        if raw.lower() in ("none", "null"):
            return None
        hint = next(a for a in args if a is not type(None))
    try:
        if hint is int:
            value = float(raw)  # accepts 1e5
            if value.is_integer():
                return int(value)
        elif hint is float:
            return float(raw)
        elif hint is bool:
            if raw.lower() in ("1", "true", "yes", "0", "false", "no"):
                return raw.lower() in ("1", "true", "yes")
        elif hint is str:
            return raw
        elif typing.get_origin(hint) is tuple:
            return tuple(int(x) for x in raw.strip("()").split(",") if x.strip())
    except ValueError:
        pass
    type_name = "comma-separated ints" if typing.get_origin(hint) is tuple else hint.__name__
    raise TaskRLError(f"{name}={raw!r} is not a valid {type_name}")


def apply_overrides(config: RunConfig, overrides: list[str]) -> RunConfig:
    """Apply ``key=value`` strings to a config; unknown keys list the valid ones."""
    hints = typing.get_type_hints(type(config))
    changes: dict[str, Any] = {}
    valid = ", ".join(f.name for f in fields(config))
    for item in overrides:
        if "=" not in item:
            raise TaskRLError(f"override {item!r} is not key=value; valid keys: {valid}")
        key, raw = item.split("=", 1)
        if key not in hints:
            raise TaskRLError(f"unknown config key {key!r}; valid keys: {valid}")
        changes[key] = _parse_value(key, raw, hints[key])
    return dataclasses.replace(config, **changes).validate()
