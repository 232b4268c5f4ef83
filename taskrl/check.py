"""``taskrl check [ENV ...]``: conformance checks of task families and envs.

For every env name (default: every registered task family, :data:`taskrl.registry.TASK_FAMILIES`):

* ``env_checker`` — gymnasium's own checker (``gymnasium.utils.env_checker.check_env``:
  spaces, reset / step signatures and dtypes, seeding);
* ``seeded_reset`` — ``reset(seed=s)`` twice gives the same observation, and the same seeded
  action sequence then gives the same observations and rewards (runs are reproducible);
* ``in_space`` — on a random rollout every observation lies in ``observation_space`` and every
  observation and reward is finite;
* ``batched_reward`` (relabelable families) — the pure batched ``reward(s, a, s' | z)`` that
  relabelers call equals the reward ``step`` returned, on random transitions under the
  episode's z and under other tasks z' (thesis 001, Algorithm 3, lines 6-8: one source of
  truth for relabeling);
* ``set_task`` (families with ``set_task``) — a wrong-size or non-finite z is rejected with a
  :class:`~taskrl.errors.TaskRLError`.

A check that does not apply to an env (no batched reward, no ``set_task``) reports ``n/a``.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from taskrl.errors import TaskRLError


@dataclass(frozen=True)
class CheckResult:
    env: str
    check: str
    status: str
    """``ok``, ``FAIL`` or ``n/a``."""
    detail: str = ""


def _build(name: str) -> Any:
    """The raw env of ``name``: a registered family as itself (not task-conditioned), a
    gymnasium id through ``gymnasium.make``."""
    from taskrl.tasks.registry import _make_registered, is_registered, make_gym

    return _make_registered(name) if is_registered(name) else make_gym(name)


def _close(env: Any) -> None:
    close = getattr(env, "close", None)
    if close is not None:
        close()


def _rollout(env: Any, steps: int, seed: int) -> dict[str, list[Any]]:
    """``steps`` random steps from ``reset(seed=seed)`` (resetting at episode ends), with the
    actions drawn from the action space seeded by ``seed``."""
    env.action_space.seed(seed)
    obs, _ = env.reset(seed=seed)
    out: dict[str, list[Any]] = {"obs": [obs], "next_obs": [], "actions": [], "rewards": [],
                                 "tasks": [], "first": [True]}
    for _ in range(steps):
        action = env.action_space.sample()
        task = getattr(env.unwrapped, "task", None)
        next_obs, reward, terminated, truncated, _ = env.step(action)
        out["actions"].append(action)
        out["next_obs"].append(next_obs)
        out["rewards"].append(float(reward))
        out["tasks"].append(None if task is None else np.array(task))
        if terminated or truncated:
            next_obs, _ = env.reset()
            out["first"].append(True)
        else:
            out["first"].append(False)
        out["obs"].append(next_obs)
    return out


def _check_env_checker(name: str, steps: int, seed: int) -> tuple[str, str]:
    from gymnasium.utils.env_checker import check_env

    env = _build(name)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # the checker warns on style; it raises on errors
            check_env(env.unwrapped, skip_render_check=True)
    finally:
        _close(env)
    return "ok", ""


def _check_seeded_reset(name: str, steps: int, seed: int) -> tuple[str, str]:
    a, b = _build(name), _build(name)
    try:
        ra, rb = _rollout(a, steps, seed), _rollout(b, steps, seed)
    finally:
        _close(a)
        _close(b)
    for key in ("obs", "rewards"):
        for t, (x, y) in enumerate(zip(ra[key], rb[key], strict=True)):
            if not np.array_equal(np.asarray(x), np.asarray(y)):
                return "FAIL", f"two envs reset with seed {seed} differ in {key} at step {t}"
    return "ok", f"{steps} steps equal"


def _check_in_space(name: str, steps: int, seed: int) -> tuple[str, str]:
    env = _build(name)
    try:
        ro = _rollout(env, steps, seed)
        space = env.observation_space
    finally:
        _close(env)
    for t, obs in enumerate(ro["obs"]):
        if not np.all(np.isfinite(obs)):
            return "FAIL", f"non-finite observation at step {t}"
        if not space.contains(np.asarray(obs, dtype=space.dtype)):
            return "FAIL", f"observation at step {t} is outside the observation space"
    if not np.all(np.isfinite(ro["rewards"])):
        return "FAIL", f"non-finite reward at step {int(np.argmin(np.isfinite(ro['rewards'])))}"
    return "ok", f"{len(ro['obs'])} observations"


def _check_batched_reward(name: str, steps: int, seed: int) -> tuple[str, str]:
    from taskrl.tasks.registry import relabelable

    if not relabelable(name):
        return "n/a", "no batched task reward"
    env = _build(name)
    try:
        ro = _rollout(env, steps, seed)
        ok, where = _rewards_match(env, ro["obs"][:steps], ro["actions"], ro["next_obs"],
                                   np.stack(ro["tasks"]), ro["rewards"])
        if not ok:
            return "FAIL", f"batched reward differs from the stepped one ({where})"
        # Other tasks z': stepping the same actions under z' gives the batched reward under z'.
        for k, z2 in enumerate(env.sample_tasks(np.random.default_rng(seed + 1), 3)):
            env.reset(seed=seed, options={"task": z2})
            o, obs, nxt, rewards = ro["obs"][0], [], [], []
            for a in ro["actions"]:
                n, r, terminated, truncated, _ = env.step(a)
                obs.append(o)
                nxt.append(n)
                rewards.append(float(r))
                o = n
                if terminated or truncated:
                    break
            ok, where = _rewards_match(env, obs, ro["actions"][:len(obs)], nxt,
                                       np.broadcast_to(z2, (len(obs), len(z2))), rewards)
            if not ok:
                return "FAIL", f"batched reward under another task (#{k}) differs ({where})"
    finally:
        _close(env)
    return "ok", f"{steps} transitions, 3 other tasks"


def _rewards_match(env: Any, obs: list[Any], actions: list[Any], next_obs: list[Any],
                   z: np.ndarray, stepped: list[float]) -> tuple[bool, str]:
    """Whether ``env.reward`` over the whole batch equals the stepped rewards (step clips
    actions to [-1, 1], so the batch does too)."""
    batched = np.asarray(env.reward(np.stack(obs), np.clip(np.stack(actions), -1.0, 1.0)
                                    .astype(np.float32), np.stack(next_obs), z))
    r = np.asarray(stepped, dtype=np.float64)
    if batched.shape != r.shape:
        return False, f"shape {batched.shape} vs {r.shape}"
    if np.allclose(batched, r, rtol=1e-5, atol=1e-6):
        return True, ""
    t = int(np.argmax(np.abs(batched - r)))
    return False, f"step {t}: {batched[t]:.6g} vs {r[t]:.6g}"


def _check_set_task(name: str, steps: int, seed: int) -> tuple[str, str]:
    env = _build(name)
    try:
        fam = env.unwrapped
        if not callable(getattr(fam, "set_task", None)) or not hasattr(fam, "task_dim"):
            return "n/a", "no set_task"
        dim = int(fam.task_dim)
        bad = {"wrong size": np.zeros(dim + 1, np.float32),
               "non-finite": np.full(dim, np.nan, np.float32),
               "infinite": np.full(dim, np.inf, np.float32)}
        if dim == 0:
            bad.pop("non-finite")
            bad.pop("infinite")
        for label, z in bad.items():
            try:
                fam.set_task(z)
            except TaskRLError:
                continue
            return "FAIL", f"set_task accepted a {label} task vector"
    finally:
        _close(env)
    return "ok", f"rejects {', '.join(bad)} z"


CHECKS: dict[str, Callable[[str, int, int], tuple[str, str]]] = {
    "env_checker": _check_env_checker,
    "seeded_reset": _check_seeded_reset,
    "in_space": _check_in_space,
    "batched_reward": _check_batched_reward,
    "set_task": _check_set_task,
}


def check_env_name(name: str, steps: int = 64, seed: int = 0) -> list[CheckResult]:
    """Every check of :data:`CHECKS` on the env ``name``; an exception inside a check is its
    ``FAIL`` (with the exception's first line), never a crash."""
    from taskrl.tasks.registry import check_env_name as check_name

    check_name(name)
    out = []
    for check, fn in CHECKS.items():
        try:
            status, detail = fn(name, steps, seed)
        except Exception as exc:  # noqa: BLE001 - a failing env is a FAIL row, not a crash
            status = "FAIL"
            detail = f"{type(exc).__name__}: {' '.join(str(exc).split())[:200]}"
        out.append(CheckResult(name, check, status, detail))
    return out


def default_envs() -> list[str]:
    """Every registered task family, by its ``example`` env name where the bare name needs an
    option (``ML1`` → ``ML1:task=reach-v3``)."""
    from taskrl.registry import TASK_FAMILIES

    return [e.trait("example", e.name) for e in TASK_FAMILIES.entries()]


def run_checks(names: list[str] | None = None, steps: int = 64, seed: int = 0,
               echo: Callable[[str], None] | None = print) -> list[CheckResult]:
    """:func:`check_env_name` over ``names`` (default: :func:`default_envs`), printing one
    line per check through ``echo``."""
    results: list[CheckResult] = []
    for name in names or default_envs():
        for r in check_env_name(name, steps=steps, seed=seed):
            results.append(r)
            if echo is not None:
                echo(f"{r.env:<20} {r.check:<15} {r.status:<5} {r.detail}")
    return results
