"""Snapshots of a running gymnasium env, so a checkpoint taken mid-episode resumes exactly.

Covers MuJoCo envs (the integration state of ``mj_getState(mjSTATE_INTEGRATION)``,
warm-starts included, plus the derived kinematics that gymnasium's envs read *before* a step,
e.g. Ant's torso ``xpos``; restoring them instead of calling ``mj_forward`` makes the next
steps bit-identical: ``mj_step`` itself recomputes everything else), the unwrapped env's
``np_random`` and the ``TimeLimit`` step counter. Envs of this package may add their own
fields through ``get_extra_state`` / ``set_extra_state``.
"""


from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

# mjData fields computed by the last mj_step's forward pass that envs read before stepping.
_DERIVED = ("xpos", "xquat", "xmat", "xipos", "ximat", "geom_xpos", "geom_xmat", "site_xpos",
            "site_xmat", "subtree_com", "cvel", "cfrc_ext", "cinert")


def _time_limit(env: gym.Env) -> Any:
    while env is not None:
        if isinstance(env, gym.wrappers.TimeLimit):
            return env
        env = getattr(env, "env", None)
    return None


def get_env_state(env: gym.Env) -> tuple[np.ndarray, dict[str, Any]]:
    """``(array, meta)``: the MuJoCo integration state (empty if none) and JSON-able extras."""
    u = env.unwrapped
    meta: dict[str, Any] = {"np_random": u.np_random.bit_generator.state}
    tl = _time_limit(env)
    if tl is not None:
        meta["elapsed_steps"] = tl._elapsed_steps
    if hasattr(u, "get_extra_state"):
        meta["extra"] = u.get_extra_state()
    array = np.zeros(0, np.float64)
    if hasattr(u, "model") and hasattr(u, "data"):
        import mujoco

        spec = mujoco.mjtState.mjSTATE_INTEGRATION
        state = np.empty(mujoco.mj_stateSize(u.model, spec), np.float64)
        mujoco.mj_getState(u.model, u.data, state, spec)
        array = np.concatenate([state, *(getattr(u.data, f).ravel() for f in _DERIVED)])
    return array, meta


def set_env_state(env: gym.Env, array: np.ndarray, meta: dict[str, Any]) -> None:
    """Restore what :func:`get_env_state` saved into an env of the same kind."""
    u = env.unwrapped
    if getattr(u, "_np_random", None) is None:
        env.reset()  # creates np_random and satisfies OrderEnforcing before the overwrite
    u.np_random.bit_generator.state = meta["np_random"]
    tl = _time_limit(env)
    if tl is not None and "elapsed_steps" in meta:
        tl._elapsed_steps = meta["elapsed_steps"]
    if "extra" in meta:
        u.set_extra_state(meta["extra"])
    if array.size:
        import mujoco

        spec = mujoco.mjtState.mjSTATE_INTEGRATION
        n = mujoco.mj_stateSize(u.model, spec)
        mujoco.mj_setState(u.model, u.data, np.asarray(array[:n], np.float64), spec)
        offset = n
        for field in _DERIVED:
            target = getattr(u.data, field)
            target[...] = array[offset : offset + target.size].reshape(target.shape)
            offset += target.size
