"""AntDirection (thesis 001 §3.6, Fig 3.4 e): run in the direction θ given by the task.

On gymnasium's Ant-v5 (:class:`~taskrl.tasks.halfcheetah_mo.MujocoTaskFamily`: gymnasium's reset
noise from the family RNG, time limit 1000 reported as ``truncated``). The observation is Ant-v5's
105-d ``[qpos[2:] (13), qvel (14), clip(cfrc_ext[1:], -1, 1) (78)]``. z = (θ,), θ ~ U[−π, π];
the 25 evaluation tasks are evenly spaced angles θ_k = −π + 2πk/25 (docs/originals.md). The reward
(docs/originals.md; thesis 001 §3.6 gives only its first term)::

    r(s, a, s' | θ) = ‖v_xy‖ · 1[cos∠(v_xy, (cos θ, sin θ)) > cos 15°]
                      − 0.5 ‖a‖² − 0.5e-3 Σ clip(cfrc_ext, −1, 1)² + 1

(the last three weights are the family's options ``ctrl_cost``, ``contact_cost`` and
``alive_bonus``; all zero gives the thesis' formula, the direction term alone), with
``v_xy = qvel[0:2]`` of ``next_obs`` (the torso's linear velocity; the original took the
finite difference of the torso position, which is not in the observation) and the contact
forces of ``next_obs``. The episode terminates when the torso height qpos[2] leaves [0.2, 1]
(or the state is non-finite), as Ant-v5 does.

The reward is not linear in z (the indicator), so there is no ``reward_features`` fast path.
Compact-input fast path (for relabelers; same contract on every family of issue 12):
``reward_inputs(obs, action, next_obs, xp) -> (..., 3)`` = ``[v_x, v_y, rest]`` with ``rest`` the
z-independent part (alive bonus − control − contact costs), and
``reward_from_inputs(inputs, z, xp) -> (...)``; ``reward`` is defined as their composition. Scoring
K candidates over N cached trajectories from the cached ``(N, T, 3)`` inputs instead of the
105-d observations is ~15x faster here (XLA re-reads the strided observations once per candidate).
"""

from __future__ import annotations

import math
from types import ModuleType
from typing import Any

import numpy as np

from taskrl.errors import TaskRLError
from taskrl.tasks.base import Array
from taskrl.tasks.halfcheetah_mo import MujocoTaskFamily

_COS_15 = math.cos(math.radians(15.0))


class AntDirection(MujocoTaskFamily):
    """Ant-v5 running in direction θ (see the module docstring for the reward).

    Options (``AntDirection:horizon=200,alive_bonus=0``): ``horizon`` (time limit, default 1000)
    and the weights of the z-independent terms, each a number ≥ 0: ``alive_bonus`` (default 1),
    ``ctrl_cost`` (0.5) and ``contact_cost`` (0.5e-3), the original code's. Thesis 001 §3.6
    writes the reward as the direction term alone; ``alive_bonus=0,ctrl_cost=0,contact_cost=0``
    is that formula (termination on falling stays).
    """

    task_dim = 1
    CTRL_COST = 0.5
    CONTACT_COST = 0.5e-3
    ALIVE_BONUS = 1.0
    HEALTHY_Z = (0.2, 1.0)
    VEL = slice(13, 15)  # qvel[0:2] in the observation
    CONTACT = slice(27, None)  # clipped contact forces in the observation
    OPTIONS = ("horizon", "alive_bonus", "ctrl_cost", "contact_cost")

    def __init__(self, horizon: int = 1000, alive_bonus: float = ALIVE_BONUS,
                 ctrl_cost: float = CTRL_COST, contact_cost: float = CONTACT_COST) -> None:
        from gymnasium.envs.mujoco.ant_v5 import AntEnv

        for name, value in (("alive_bonus", alive_bonus), ("ctrl_cost", ctrl_cost),
                            ("contact_cost", contact_cost)):
            if isinstance(value, bool) or not isinstance(value, int | float) \
                    or not math.isfinite(value) or value < 0:
                raise TaskRLError(f"AntDirection option {name}={value!r} must be a number >= 0; "
                                  f"AntDirection options: {', '.join(self.OPTIONS)}")
        self.alive_bonus = float(alive_bonus)
        self.ctrl_cost = float(ctrl_cost)
        self.contact_cost = float(contact_cost)
        super().__init__(AntEnv(), horizon)

    def reward_identity(self) -> tuple[Any, ...]:
        """The reward depends on the class and the three weights (the relabelers' cache keys)."""
        return (type(self), self.alive_bonus, self.ctrl_cost, self.contact_cost)

    def sample_tasks(self, rng: np.random.Generator, n: int) -> np.ndarray:
        return rng.uniform(-math.pi, math.pi, size=(n, 1)).astype(np.float32)

    def eval_tasks(self) -> np.ndarray:
        """25 evenly spaced directions θ_k = −π + 2πk/25 (docs/originals.md)."""
        k = np.arange(self.n_eval_tasks)
        return (-math.pi + 2 * math.pi * k / self.n_eval_tasks).astype(np.float32)[:, None]

    def reward_inputs(self, obs: Array, action: Array, next_obs: Array,
                      xp: ModuleType = np) -> Array:
        """``[v_x, v_y, rest]`` of each step, ``(..., 3)``: the torso velocity of ``next_obs`` and
        the z-independent part ``alive_bonus − ctrl_cost ‖a‖² − contact_cost Σ clip(contact,
        −1, 1)²`` (by default 1, 0.5 and 0.5e-3)."""
        v = next_obs[..., AntDirection.VEL]
        contact = xp.clip(next_obs[..., AntDirection.CONTACT], -1.0, 1.0)
        rest = (self.alive_bonus
                - self.ctrl_cost * xp.sum(action * action, axis=-1)
                - self.contact_cost * xp.sum(contact * contact, axis=-1))
        vx, vy, rest = xp.broadcast_arrays(v[..., 0], v[..., 1], rest)
        return xp.stack([vx, vy, rest], axis=-1)

    @staticmethod
    def reward_from_inputs(inputs: Array, z: Array, xp: ModuleType = np) -> Array:
        """r = ‖v‖ · 1[cos∠(v, (cos θ, sin θ)) > cos 15°] + rest from :meth:`reward_inputs`."""
        vx, vy, rest = inputs[..., 0], inputs[..., 1], inputs[..., 2]
        speed = xp.sqrt(vx * vx + vy * vy)
        theta = z[..., 0]
        along = vx * xp.cos(theta) + vy * xp.sin(theta)
        # cos∠(v, u) > cos 15°  ⇔  v·u > cos 15° ‖v‖ (false for v = 0)
        return xp.where(along > _COS_15 * speed, speed, 0.0) + rest

    def reward(self, obs: Array, action: Array, next_obs: Array, z: Array,
               xp: ModuleType = np) -> Array:
        return AntDirection.reward_from_inputs(self.reward_inputs(obs, action, next_obs, xp), z, xp)

    @staticmethod
    def step_metrics(obs: Array, action: Array, next_obs: Array, z: Array,
                     xp: ModuleType = np) -> dict[str, Array]:
        """``direction_velocity``: the torso velocity along the commanded direction,
        ``v_xy · (cos θ, sin θ)`` (positive: running the way the task says; an ant that only
        stands scores ≈ 0 however high its alive bonus makes the return), and
        ``on_direction``: 1 where the reward's 15° cone pays the speed."""
        v = next_obs[..., AntDirection.VEL]
        theta = z[..., 0]
        along = v[..., 0] * xp.cos(theta) + v[..., 1] * xp.sin(theta)
        speed = xp.sqrt(v[..., 0] ** 2 + v[..., 1] ** 2)
        return {"direction_velocity": along,
                "on_direction": xp.where(along > _COS_15 * speed, 1.0, 0.0)}

    @staticmethod
    def terminal(next_obs: Array, xp: ModuleType = np) -> Array:
        """Torso height qpos[2] (= obs[0]) outside [0.2, 1], or a non-finite state."""
        z = next_obs[..., 0]
        low, high = AntDirection.HEALTHY_Z
        finite = xp.all(xp.isfinite(next_obs[..., :27]), axis=-1)
        return ~(finite & (z >= low) & (z <= high))
