"""Multi-process env sampler: worker processes step slices of the envs over shared memory.

:class:`SharedMemorySampler` steps ``N`` envs built by :func:`taskrl.tasks.registry.make_env`
(one name for all, or one per env) in lockstep with one batched action and returns a
:class:`~taskrl.rollout.vector.StepResult` per step: next observations (auto-reset), rewards,
``terminated`` / ``truncated``, the last observation of each episode that ended, task ids, the
returns and end-of-episode records (Meta-World ``EpisodeRecord``) of the episodes that ended.
Every env is stepped by :func:`~taskrl.rollout.vector.step_slice`, whoever steps it, so the
in-process mode (``n_workers = 0``) and the worker mode give the same trajectories bit for bit.

With ``n_workers = W > 0`` worker ``w`` owns a contiguous slice of the envs; the main process
may own the first ``main_envs`` envs itself and steps them while the workers step theirs.
Observations, actions, rewards, flags, task ids and returns live in one
:mod:`multiprocessing.shared_memory` block written in place (no per-step pickling); a step
costs one command byte per worker down a pipe and one byte back (a pipe round trip ≈ 18 µs
against ≈ 430 µs for one Ant Gather step). The rare end-of-episode records ride back on that
reply, pickled. Workers are started with ``spawn`` (the parent holds JAX threads; forking it
is unsafe) and never import JAX.
"""

from __future__ import annotations

import contextlib
import os
import pickle
import signal
import traceback
import weakref
from collections.abc import Sequence
from multiprocessing import get_context
from multiprocessing.connection import Connection
from multiprocessing.shared_memory import SharedMemory
from typing import Any, Self

import gymnasium as gym
import numpy as np

from taskrl.checkpoint import ENV_PREFIX, SAMPLER_PREFIX, leaf_key
from taskrl.errors import NonFiniteEnvError, TaskRLError
from taskrl.rollout.env_state import get_env_state, set_env_state
from taskrl.rollout.vector import StepResult, step_slice
from taskrl.stop import STOP_SIGNALS
from taskrl.tasks.registry import make_env

EnvState = tuple[np.ndarray, dict[str, Any]]
ResetOptions = dict[str, Any] | None

_STEP, _OK, _ERR = b"s", b"k", b"E"


class ActionRepeat(gym.Wrapper):
    """Repeat each action ``k`` env steps and sum the rewards (stops early at an episode end)."""

    def __init__(self, env: gym.Env, k: int) -> None:
        super().__init__(env)
        self.k = k

    def step(self, action: Any):
        total = 0.0
        for _ in range(self.k):
            obs, r, term, trunc, info = self.env.step(action)
            total += float(r)
            if term or trunc:
                break
        return obs, total, term, trunc, info


def build_env(name: str, action_repeat: int = 1) -> gym.Env:
    """``make_env(name)``, wrapped in :class:`ActionRepeat` when ``action_repeat > 1``."""
    env = make_env(name)
    return ActionRepeat(env, action_repeat) if action_repeat > 1 else env


# ---- shared-memory layout ------------------------------------------------------------------
Layout = dict[str, tuple[int, tuple[int, ...], str]]
_STEP_FIELDS = ("obs", "final_obs", "rewards", "terminated", "truncated", "task_ids")


def _layout(n: int, obs_shape: tuple[int, ...], act_dim: int, act_dtype: str) -> Layout:
    """name → (byte offset, shape, dtype) of each array in the block (64-byte aligned)."""
    specs = {
        "obs": ((n, *obs_shape), "float32"), "final_obs": ((n, *obs_shape), "float32"),
        "actions": ((n, act_dim), act_dtype), "low": ((act_dim,), act_dtype),
        "high": ((act_dim,), act_dtype), "rewards": ((n,), "float32"),
        "terminated": ((n,), "bool"), "truncated": ((n,), "bool"), "task_ids": ((n,), "int32"),
        "active": ((n,), "bool"), "ep_returns": ((n,), "float64"), "finished": ((n,), "float64"),
    }
    out, offset = {}, 0
    for name, (shape, dtype) in specs.items():
        out[name] = (offset, shape, dtype)
        size = int(np.prod(shape)) * np.dtype(dtype).itemsize
        offset += (size + 63) // 64 * 64
    return out


def _views(buf: Any, layout: Layout) -> dict[str, np.ndarray]:
    return {name: np.ndarray(shape, dtype, buffer=buf, offset=off)
            for name, (off, shape, dtype) in layout.items()}


def _nbytes(layout: Layout) -> int:
    return max(off + int(np.prod(shape)) * np.dtype(dt).itemsize
               for off, shape, dt in layout.values())


class _Slice:
    """Envs ``lo:hi`` and their rows of the block: what one process steps."""

    def __init__(self, envs: list[gym.Env], lo: int, hi: int, v: dict[str, np.ndarray]) -> None:
        self.envs, self.lo, self.hi, self.v = envs, lo, hi, v
        self.rows = {k: v[k][lo:hi] for k in (*_STEP_FIELDS, "actions", "active", "ep_returns",
                                             "finished")}

    def step(self, autoreset: bool, masked: bool) -> dict[int, Any]:
        r = self.rows
        finished, records = step_slice(
            self.envs, r["actions"], self.v["low"], self.v["high"], r["ep_returns"], r,
            offset=self.lo, autoreset=autoreset, active=r["active"] if masked else None)
        r["finished"][r["terminated"] | r["truncated"]] = finished
        return records

    def reset(self, seeds: Sequence[int | None], options: Sequence[ResetOptions]) -> None:
        r = self.rows
        for i, (env, seed, opt) in enumerate(zip(self.envs, seeds, options, strict=True)):
            o, info = env.reset(seed=seed, options=opt)
            r["obs"][i] = o
            r["task_ids"][i] = int(info.get("task_id", 0))
        r["final_obs"][...] = r["obs"]
        r["ep_returns"][...] = 0.0


# ---- worker process ------------------------------------------------------------------------
def _worker_main(conn: Connection, env_names: list[str], action_repeat: int, lo: int, hi: int,
                 shm_name: str, layout: Layout, autoreset: bool, cpu: int | None) -> None:
    """Own envs ``lo:hi``; answer one command per message until ``close`` or a closed pipe."""
    shm = None
    for s in STOP_SIGNALS:  # the parent stops us (closing the pipe): a Ctrl-C, Slurm's or a
        signal.signal(s, signal.SIG_IGN)  # sweep's signal to the group checkpoints it first
    try:
        if cpu is not None:
            os.sched_setaffinity(0, {cpu})
        envs = [build_env(name, action_repeat) for name in env_names]
        shm = SharedMemory(name=shm_name)
        part = _Slice(envs, lo, hi, _views(shm.buf, layout))
        conn.send_bytes(_OK)
    except Exception as exc:  # noqa: BLE001 - any start-up failure goes to the parent
        conn.send_bytes(_ERR + _describe(exc).encode())
        return
    try:
        while True:
            try:
                msg = conn.recv_bytes()
            except (EOFError, OSError):  # the parent went away
                return
            try:
                if msg[:1] == _STEP:
                    records = part.step(autoreset, masked=msg[1:2] == b"m")
                    conn.send_bytes(_OK + pickle.dumps(records) if records else _OK)
                    continue
                cmd, arg = pickle.loads(msg)
                if cmd == "close":
                    conn.send_bytes(_OK)
                    return
                if cmd == "reset":
                    part.reset(*arg)
                    conn.send_bytes(_OK)
                elif cmd == "get_states":
                    conn.send_bytes(pickle.dumps([get_env_state(e) for e in envs]))
                elif cmd == "set_states":
                    for e, (array, meta) in zip(envs, arg, strict=True):
                        set_env_state(e, array, meta)
                    conn.send_bytes(_OK)
                else:
                    raise ValueError(f"unknown sampler command {cmd!r}")
            except Exception as exc:  # noqa: BLE001 - reported, then the next command
                conn.send_bytes(_ERR + _describe(exc).encode())
    finally:
        del part
        shm.close()


def _describe(exc: BaseException) -> str:
    """``Type: message (file:line)`` of the innermost frame, on one line."""
    tb = traceback.extract_tb(exc.__traceback__)
    where = f" ({tb[-1].filename.rsplit('/', 1)[-1]}:{tb[-1].lineno})" if tb else ""
    return f"{type(exc).__name__}: {exc}{where}".replace("\n", " ")


def _shutdown(procs: list[Any], conns: list[Connection], shm: SharedMemory | None) -> None:
    """Stop the workers (politely, then by force) and free the shared memory."""
    for conn in conns:
        with contextlib.suppress(Exception):
            conn.send_bytes(pickle.dumps(("close", None)))
    for p in procs:
        p.join(timeout=5.0)
        if p.is_alive():
            p.terminate()
            p.join(timeout=5.0)
        if p.is_alive():
            p.kill()
            p.join()
    for conn in conns:
        conn.close()
    if shm is not None:
        with contextlib.suppress(BufferError):  # a caller still holds a view: unlink anyway
            shm.close()
        with contextlib.suppress(FileNotFoundError):
            shm.unlink()


class SharedMemorySampler:
    """``n_envs`` envs ``make_env(name)`` (action repeat ``action_repeat``) stepped in lockstep.

    Args:
        env_name: one env name for every env, or a sequence of ``n_envs`` names (env ``i``
            gets ``env_name[i]``, e.g. V-MPO's ``bind_tasks``: env i bound to train class
            i mod C). All envs must share the observation and action spaces.
        n_envs: number of envs ``N``.
        n_workers: worker processes, each owning a contiguous slice of the envs not stepped
            here (sizes differ by at most one); 0 steps every env in this process.
        seed: :meth:`reset` seeds env ``i`` with ``seed + i`` unless seeds are given.
        action_repeat: :class:`ActionRepeat` around every env when > 1.
        autoreset: reset an env as soon as its episode ends (training); False leaves it at
            its last observation until :meth:`reset` (evaluation episodes).
        main_envs: with workers, the first ``main_envs`` envs are stepped by this process
            while the workers step theirs (default 0: workers step all of them).
        pin_workers: pin worker ``w`` to CPU ``w mod #cpus`` (of the CPUs this process may use).
        start_method: ``spawn`` or ``forkserver`` (``fork`` is refused: JAX holds threads).

    Actions are cast to the action space's dtype and clipped to ``[low, high]``. A worker
    exception closes the sampler and is raised here as a one-line :class:`TaskRLError` naming
    the env and the exception. Shapes: ``obs (N, *obs_shape)`` float32,
    ``actions (N, act_dim)``.
    """

    def __init__(self, env_name: str | Sequence[str], n_envs: int, n_workers: int = 0,
                 seed: int = 0, action_repeat: int = 1, autoreset: bool = True,
                 main_envs: int = 0, pin_workers: bool = False, start_method: str = "spawn",
                 envs: list[gym.Env] | None = None) -> None:
        names = [env_name] * n_envs if isinstance(env_name, str) else list(env_name)
        if n_envs < 1 or n_workers < 0 or action_repeat < 1 or main_envs < 0:
            raise TaskRLError(f"need n_envs >= 1, n_workers >= 0, action_repeat >= 1 and "
                              f"main_envs >= 0, got {n_envs}, {n_workers}, {action_repeat}, "
                              f"{main_envs}")
        if len(names) != n_envs:
            raise TaskRLError(f"{len(names)} env names for n_envs={n_envs}; give one name or "
                              "one per env")
        if n_workers > n_envs - (main_envs if n_workers else 0):
            raise TaskRLError(f"sampler_workers={n_workers} exceeds n_envs={n_envs} less "
                              f"main_envs={main_envs}; use at most one worker per env")
        if start_method == "fork":
            raise TaskRLError("start_method='fork' is unsafe once JAX is imported; use 'spawn' "
                              "or 'forkserver'")
        if envs is not None and (n_workers or len(envs) != n_envs):
            raise TaskRLError("prebuilt envs are stepped in this process: n_workers must be 0 "
                              "and len(envs) == n_envs")
        self.env_names, self.n_envs, self.n_workers = names, n_envs, n_workers
        self.env_name = names[0]
        self.seed, self.action_repeat, self.autoreset = seed, action_repeat, autoreset
        self.main_envs = main_envs if n_workers else n_envs
        self._closed = False
        self._pending = False
        self._masked = False
        self._procs: list[Any] = []
        self._conns: list[Connection] = []
        self._shm: SharedMemory | None = None
        self._finalizer: weakref.finalize | None = None
        m = self.main_envs
        if envs is not None:
            self.envs: list[gym.Env] = list(envs)
        else:
            self.envs = [build_env(name, action_repeat) for name in names[:m]]
        probe = self.envs[0] if self.envs else build_env(names[0], action_repeat)
        self.observation_space, self.action_space = probe.observation_space, probe.action_space
        if not isinstance(self.action_space, gym.spaces.Box):
            raise TaskRLError(f"the sampler needs a Box action space, {self.env_name} has "
                              f"{self.action_space}")
        self._act_dtype = np.dtype(self.action_space.dtype)
        obs_shape = tuple(self.observation_space.shape or ())
        layout = _layout(n_envs, obs_shape, self.action_space.shape[0], self._act_dtype.str)
        if n_workers == 0:
            self._v = _views(bytearray(_nbytes(layout)), layout)
        else:
            if not self.envs:
                probe.close()
            self._shm = SharedMemory(create=True, size=_nbytes(layout))
            self._v = _views(self._shm.buf, layout)
            for arr in self._v.values():
                arr[...] = 0
        self._v["low"][...], self._v["high"][...] = self.action_space.low, self.action_space.high
        self._main = _Slice(self.envs, 0, m, self._v)
        bounds = np.cumsum([m] + [len(a) for a in np.array_split(np.arange(n_envs - m),
                                                                 max(n_workers, 1))])
        self.slices = [(int(bounds[w]), int(bounds[w + 1])) for w in range(n_workers)]
        if n_workers == 0:
            return
        ctx = get_context(start_method)
        cpus = sorted(os.sched_getaffinity(0)) if pin_workers else []
        self._finalizer = weakref.finalize(self, _shutdown, self._procs, self._conns, self._shm)
        try:
            for w, (lo, hi) in enumerate(self.slices):
                parent, child = ctx.Pipe()
                cpu = cpus[w % len(cpus)] if cpus else None
                p = ctx.Process(target=_worker_main, name=f"taskrl-sampler-{w}", daemon=True,
                                args=(child, names[lo:hi], action_repeat, lo, hi,
                                      self._shm.name, layout, autoreset, cpu))
                p.start()
                child.close()  # so a dead worker shows up as EOF here
                self._procs.append(p)
                self._conns.append(parent)
            self._gather()
        except BaseException:
            self.close()
            raise

    @classmethod
    def from_envs(cls, envs: Sequence[gym.Env], autoreset: bool = False) -> SharedMemorySampler:
        """A sampler over envs already built (stepped in this process), e.g. evaluation envs."""
        names = [getattr(e.unwrapped.spec, "id", None) or type(e.unwrapped).__name__
                 for e in envs]
        return cls(names, len(envs), autoreset=autoreset, envs=list(envs))

    # ---- plumbing ----------------------------------------------------------------------
    def _check_open(self) -> None:
        if self._closed:
            raise TaskRLError(f"the sampler for {self.env_name} is closed")

    def _gather(self) -> list[bytes]:
        """One reply per worker; an error reply or a dead worker closes the sampler and raises."""
        replies, errors = [], []
        for w, conn in enumerate(self._conns):
            try:
                reply = conn.recv_bytes()
            except (EOFError, OSError):
                code = self._procs[w].exitcode if w < len(self._procs) else None
                errors.append(f"worker {w} died (exit code {code})")
                continue
            if reply[:1] == _ERR:
                errors.append(f"worker {w}: {reply[1:].decode(errors='replace')}")
            replies.append(reply)
        if errors:
            self.close()
            raise TaskRLError(f"sampler for env {self.env_name!r} failed: {errors[0]}")
        return replies

    def _broadcast(self, cmd: str, args: Sequence[Any] | None = None) -> list[bytes]:
        for w, conn in enumerate(self._conns):
            conn.send_bytes(pickle.dumps((cmd, None if args is None else args[w])))
        return self._gather()

    def _split(self, items: Sequence[Any]) -> list[list[Any]]:
        return [list(items[lo:hi]) for lo, hi in self.slices]

    # ---- API ---------------------------------------------------------------------------
    def reset(self, seeds: Sequence[int | None] | None = None,
              options: Sequence[ResetOptions] | None = None) -> np.ndarray:
        """Reset every env (env ``i`` with ``seeds[i]``, default ``seed + i``, and reset
        ``options[i]``, e.g. ``{"task": z}`` or ``{"task_name": ..., "task_index": ...}``) and
        zero the episode returns; returns ``obs (N, *obs_shape)`` float32 (the task ids of the
        new episodes are then :attr:`task_ids`)."""
        self._check_open()
        seeds = list(seeds) if seeds is not None else [self.seed + i for i in range(self.n_envs)]
        options = list(options) if options is not None else [None] * self.n_envs
        if len(seeds) != self.n_envs or len(options) != self.n_envs:
            raise TaskRLError(f"reset needs {self.n_envs} seeds and options, got {len(seeds)} "
                              f"and {len(options)}")
        self._pending = False
        m = self.main_envs
        for conn, (lo, hi) in zip(self._conns, self.slices, strict=True):
            conn.send_bytes(pickle.dumps(("reset", (seeds[lo:hi], options[lo:hi]))))
        try:
            self._main.reset(seeds[:m], options[:m])
        finally:
            if self._conns:
                self._gather()
        return self._v["obs"].copy()

    def step_async(self, actions: np.ndarray, low: np.ndarray | None = None,
                   high: np.ndarray | None = None, active: np.ndarray | None = None) -> None:
        """Start stepping env ``i`` with ``clip(actions[i], low, high)`` (default: the action
        space's bounds); envs with ``active[i] = False`` are not stepped. Returns at once with
        workers (the envs of this process are stepped in :meth:`step_wait`), so the caller can
        work until :meth:`step_wait`."""
        self._check_open()
        if self._pending:
            raise TaskRLError("step_async called twice without step_wait")
        actions = np.asarray(actions, self._act_dtype)
        if actions.shape != (self.n_envs, self.action_space.shape[0]):
            raise TaskRLError(f"actions must have shape {(self.n_envs, self.action_space.shape[0])}"
                              f", got {actions.shape}")
        v = self._v
        v["actions"][...] = actions
        if low is not None:
            v["low"][...] = low
        if high is not None:
            v["high"][...] = high
        self._masked = active is not None
        if self._masked:
            v["active"][...] = active
        self._pending = True
        msg = _STEP + (b"m" if self._masked else b"")
        for conn in self._conns:
            conn.send_bytes(msg)

    def step_wait(self) -> StepResult:
        """Finish the step begun by :meth:`step_async`; a :class:`StepResult` (copies)."""
        self._check_open()
        if not self._pending:
            raise TaskRLError("step_wait called without step_async")
        self._pending = False
        records: dict[int, Any] = {}
        try:
            if self.main_envs:
                records.update(self._main.step(self.autoreset, self._masked))
        finally:
            replies = self._gather() if self._conns else []
        for reply in replies:
            if len(reply) > 1:
                records.update(pickle.loads(reply[1:]))
        v = self._v
        for what, x in (("observation", v["obs"]), ("final observation", v["final_obs"]),
                        ("reward", v["rewards"])):
            if not np.isfinite(x).all():  # a simulator blow-up: stop before it is learned from
                i = int(np.flatnonzero(~np.isfinite(x.reshape(len(x), -1)).all(axis=1))[0])
                raise NonFiniteEnvError(f"env {self.env_names[i]} (sampler env {i}, task id "
                                        f"{int(v['task_ids'][i])}) returned a non-finite {what}")
        terminated, truncated = v["terminated"].copy(), v["truncated"].copy()
        ended = terminated | truncated
        return StepResult(
            obs=v["obs"].copy(), rewards=v["rewards"].copy(), terminated=terminated,
            truncated=truncated, final_obs=v["final_obs"].copy(), task_ids=v["task_ids"].copy(),
            finished=[float(x) for x in v["finished"][ended]],
            records=dict(sorted(records.items())))

    def step(self, actions: np.ndarray, low: np.ndarray | None = None,
             high: np.ndarray | None = None, active: np.ndarray | None = None) -> StepResult:
        """:meth:`step_async` then :meth:`step_wait`."""
        self.step_async(actions, low, high, active)
        return self.step_wait()

    @property
    def task_ids(self) -> np.ndarray:
        """``(N,)`` int32: the task of each env's current observation (a copy)."""
        self._check_open()
        return self._v["task_ids"].copy()

    @property
    def episode_returns(self) -> np.ndarray:
        """Running returns of the current episodes, ``(N,)`` float64 (a copy)."""
        self._check_open()
        return self._v["ep_returns"].copy()

    @episode_returns.setter
    def episode_returns(self, value: np.ndarray) -> None:
        self._check_open()
        self._v["ep_returns"][...] = value

    def get_states(self) -> list[EnvState]:
        """:func:`get_env_state` of every env, in env order (for checkpoints)."""
        self._check_open()
        for conn in self._conns:
            conn.send_bytes(pickle.dumps(("get_states", None)))
        here = [get_env_state(e) for e in self.envs]
        replies = self._gather() if self._conns else []
        return here + [s for reply in replies for s in pickle.loads(reply)]

    def set_states(self, states: Sequence[EnvState]) -> None:
        """Restore what :meth:`get_states` returned (env order)."""
        self._check_open()
        if len(states) != self.n_envs:
            raise TaskRLError(f"set_states needs {self.n_envs} env states, got {len(states)}")
        self._pending = False
        for env, (array, meta) in zip(self.envs, states[:self.main_envs], strict=True):
            set_env_state(env, array, meta)
        if self._conns:
            self._broadcast("set_states", self._split(states))

    # ---- checkpoint layout shared by the trainers ------------------------------------------
    def state_arrays(self, obs: np.ndarray) -> dict[str, np.ndarray]:
        """Checkpoint arrays: the current observations ``obs`` (the trainer's), the running
        episode returns, the task ids and every env's snapshot (``env/0000``, ...)."""
        out = {f"{SAMPLER_PREFIX}/obs": obs, f"{SAMPLER_PREFIX}/ep_returns": self.episode_returns,
               f"{SAMPLER_PREFIX}/task_ids": self.task_ids}
        out.update({leaf_key(ENV_PREFIX, i): array
                    for i, (array, _) in enumerate(self.get_states())})
        return out

    def state_meta(self) -> list[dict[str, Any]]:
        """The JSON part of every env's snapshot, in env order."""
        return [meta for _, meta in self.get_states()]

    def load_state(self, arrays: dict[str, np.ndarray], env_metas: Sequence[dict[str, Any]]
                   ) -> np.ndarray:
        """Restore :meth:`state_arrays` / :meth:`state_meta`; returns the saved observations."""
        if len(env_metas) != self.n_envs:
            raise TaskRLError(f"checkpoint holds {len(env_metas)} envs, config has n_envs="
                              f"{self.n_envs}")
        self.episode_returns = arrays[f"{SAMPLER_PREFIX}/ep_returns"]
        if f"{SAMPLER_PREFIX}/task_ids" in arrays:
            self._v["task_ids"][...] = arrays[f"{SAMPLER_PREFIX}/task_ids"]
        self.set_states([(arrays[leaf_key(ENV_PREFIX, i)], m) for i, m in enumerate(env_metas)])
        obs = arrays[f"{SAMPLER_PREFIX}/obs"].copy()
        self._v["obs"][...] = obs
        return obs

    @property
    def pids(self) -> list[int]:
        """Process ids of the workers (empty in-process)."""
        return [p.pid for p in self._procs]

    def close(self) -> None:
        """Stop the workers and free the shared memory (idempotent)."""
        if self._closed:
            return
        self._closed = True
        self._v = {}
        self._main = None  # type: ignore[assignment]
        if self._finalizer is not None:
            self._finalizer()
        for env in self.envs:
            env.close()

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
