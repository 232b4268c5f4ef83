"""The Python API: train from a preset or config, load a trained policy, act in a plain loop.

    import gymnasium as gym
    import taskrl

    run = taskrl.train("vmpo-invertedpendulum", total_steps=20_000)
    policy = taskrl.load(run.run_dir)
    env = policy.make_env()
    obs, _ = env.reset(seed=0)
    for _ in range(1000):
        obs, reward, terminated, truncated, _ = env.step(policy.act(obs))
        if terminated or truncated:
            obs, _ = env.reset()
            policy.reset()

:func:`train` is ``taskrl train`` (the same run directory, checkpoints and logs; keyword
overrides are the config's fields, typed and validated as on the command line). :func:`load`
is read-only, as ``taskrl eval``: it restores the newest good checkpoint and changes nothing
on disk. :class:`Policy` wraps the trainer's :meth:`~taskrl.trainers.base.Trainer.
acting_policy`, the one the evaluation plays, so memory cores (GTrXL, GRU), HiPPO's skill
schedule and Option-Critic's options carry over between calls until :meth:`Policy.reset`.
"""

from __future__ import annotations

import dataclasses
import typing
from pathlib import Path
from typing import Any, Self

import numpy as np

from taskrl.config import RunConfig
from taskrl.errors import TaskRLError

__all__ = ["Policy", "load", "train"]


def resolve_config(preset_or_config: str | RunConfig, **overrides: Any) -> RunConfig:
    """A preset name or a config, with ``overrides`` applied and validated (a wrong key, type
    or range is a one-line :class:`TaskRLError`, as on the command line)."""
    if isinstance(preset_or_config, str):
        from taskrl.presets import get_preset

        config = get_preset(preset_or_config)
    elif isinstance(preset_or_config, RunConfig):
        config = preset_or_config
    else:
        raise TaskRLError(f"train() takes a preset name or a config, not "
                          f"{type(preset_or_config).__name__}; `taskrl list` shows the presets")
    known = {f.name for f in dataclasses.fields(config)}
    unknown = sorted(set(overrides) - known)
    if unknown:
        raise TaskRLError(f"unknown config key {unknown[0]!r} for {type(config).__name__}; "
                          f"valid keys: {', '.join(sorted(known))}")
    hints = typing.get_type_hints(type(config))
    changes = {k: float(v) if hints[k] in (float, float | None) and isinstance(v, int)
               and not isinstance(v, bool) else v for k, v in overrides.items()}
    return dataclasses.replace(config, **changes).validate()


def train(preset_or_config: str | RunConfig, run_dir: str | Path | None = None,
          progress: bool = False, wandb_project: str | None = None, **overrides: Any):
    """Train a new run to its ``total_steps`` and return the finished
    :class:`~taskrl.run.Run` (``run.run_dir``, ``run.config``, ``run.result``: env steps,
    final eval return, curve). ``run_dir`` default: ``runs/<preset>/seed<k>``; an existing
    non-empty one is never overwritten. A stop signal checkpoints and raises
    :class:`~taskrl.stop.RunStopped`; :meth:`taskrl.run.Run.resume` continues.
    ``wandb_project``: also log to Weights & Biases (:mod:`taskrl.tracking`)."""
    from taskrl.run import Run

    config = resolve_config(preset_or_config, **overrides)
    run = Run.create(config, Path(run_dir) if run_dir is not None else None)
    run.result = run.train(progress=progress, wandb_project=wandb_project)
    return run


def load(run_dir: str | Path) -> Policy:
    """The policy of ``run_dir``'s newest good checkpoint (read-only)."""
    from taskrl.run import Run

    run = Run.open(Path(run_dir))
    return Policy(run)


class Policy:
    """A trained policy for a plain gymnasium loop: :meth:`act` on one observation ``(d,)`` or
    a batch ``(N, d)``, :meth:`reset` where an episode starts, :meth:`make_env` for the env
    it was trained on."""

    def __init__(self, run: Any) -> None:
        self._run = run
        self.trainer = run.trainer
        self.config: RunConfig = run.config
        self.run_dir: Path = run.run_dir
        self.env_steps: int = int(run.trainer.env_steps)
        self.notes: list[str] = list(run.notes)
        """What opening the run found (damaged checkpoints skipped), one line each."""
        self._policy: Any = None
        self._key: Any = None
        self._first = True
        self._batch: int | None = None
        self._space: Any = None

    def make_env(self, render_mode: str | None = None) -> Any:
        """A fresh env of the kind the run trained on (PPO's action repeat included; task
        families: reset it with ``options={"task": z}`` and act with the same ``task=z``).
        ``render_mode`` (e.g. ``"rgb_array"``) goes to ``gymnasium.make`` for a gymnasium id."""
        from taskrl.tasks.registry import is_registered, make_env, make_family, with_env_option

        name = self.config.env
        if render_mode is not None:
            if is_registered(name):
                raise TaskRLError(f"{name} is a taskrl task family and renders no frames; "
                                  "videos need a gymnasium env with rgb_array rendering")
            name = with_env_option(name, "render_mode", render_mode)
        if hasattr(self.trainer, "family"):  # Generalized Hindsight's task families
            return make_family(name)
        env = make_env(name)
        wrap = getattr(self.trainer, "env_wrapper", None)
        return wrap(env) if wrap is not None else env

    @property
    def action_space(self) -> Any:
        if self._space is None:
            env = self.make_env()
            self._space = env.action_space
            env.close()
        return self._space

    def reset(self) -> None:
        """Clear the policy's memory: the next :meth:`act` starts an episode."""
        self._first = True

    def act(self, obs: Any, task: Any = None, deterministic: bool = True,
            rng: np.random.Generator | None = None) -> np.ndarray:
        """The action for ``obs`` (``(d,)`` → ``(act_dim,)``; ``(N, d)`` → ``(N, act_dim)``),
        clipped to the env's action bounds. ``task``: the task vector of a task family (one,
        or one per row), a DIAYN skill index; None for the other algorithms. ``deterministic``:
        the policy's mean (what the evaluation plays), else a sample (``rng``, or a fresh
        Generator). Changing ``task``, ``deterministic``, ``rng`` or the batch size starts a new
        episode."""
        x = np.asarray(obs, np.float32)
        single = x.ndim == 1
        batch = x[None] if single else x
        if batch.ndim != 2:
            raise TaskRLError(f"act() takes one observation (d,) or a batch (N, d), got shape "
                              f"{x.shape}")
        key = (None if task is None else np.asarray(task).tobytes(), deterministic, id(rng),
               len(batch))
        if key != self._key:
            self._policy = self.trainer.acting_policy(deterministic=deterministic, rng=rng,
                                                      task=task)
            self._key, self._first = key, True
        first = np.full(len(batch), self._first)
        actions = np.asarray(self._policy(batch, first), np.float32)
        self._first = False
        space = self.action_space
        actions = np.clip(actions, space.low, space.high).astype(space.dtype)
        return actions[0] if single else actions

    def record_video(self, out_dir: str | Path, episodes: int = 1, seed: int = 0) -> list[Path]:
        """MP4s of ``episodes`` episodes of the deterministic policy (reset seeds ``seed, seed +
        1, …``) through gymnasium's ``RecordVideo`` into ``out_dir``; needs the ``[video]``
        extra (moviepy; pygame for the classic-control envs) and an env that renders
        ``rgb_array`` frames (MuJoCo: an OpenGL backend, ``MUJOCO_GL=egl`` or ``osmesa``)."""
        import importlib.util

        if importlib.util.find_spec("moviepy") is None:
            raise TaskRLError("--video needs moviepy: pip install 'taskrl[video]'")
        import os

        from gymnasium.wrappers import RecordVideo

        os.environ.setdefault("SDL_VIDEODRIVER", "dummy")  # pygame renders off-screen
        out = Path(out_dir)
        try:
            env = RecordVideo(self.make_env("rgb_array"), str(out), episode_trigger=lambda _: True,
                              disable_logger=True)
            for k in range(episodes):
                obs, _ = env.reset(seed=seed + k)
                self.reset()
                done = False
                while not done:
                    obs, _, terminated, truncated, _ = env.step(self.act(obs))
                    done = terminated or truncated
            env.close()
        except TaskRLError:
            raise
        except Exception as exc:  # noqa: BLE001 - a renderer that cannot start: one line
            raise TaskRLError(f"cannot render {self.config.env} to video ({type(exc).__name__}: "
                              f"{str(exc).splitlines()[0] if str(exc) else ''}); MuJoCo envs "
                              "need an OpenGL backend (MUJOCO_GL=egl or osmesa)") from None
        return sorted(out.glob("*.mp4"))

    def close(self) -> None:
        """Stop the trainer's workers (idempotent)."""
        self._run.close()

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
