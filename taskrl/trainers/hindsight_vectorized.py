"""Many seeds of the hindsight trainer in one program (thesis 001, Algorithm 3, for S seeds).

:func:`run_vectorized` trains the seeds of one hindsight config together: the agents'
parameters, optimiser states and JAX keys are stacked on a leading seed axis and every loop's
``updates_per_loop`` updates of all seeds are one XLA call
(:meth:`~taskrl.agents.offpolicy.JittedOffPolicyAgent.group_functions`: ``jax.vmap`` of the
agent's ``update_many``, one batched program, or ``lax.map`` of the single-seed program inside
the one call). Which is faster on a CPU depends on the CPU (measured: ``vmap`` 1.18x faster
than the seeds one after another on an AMD EPYC, 0.60x on an Intel Xeon, ``lax.map`` 0.82x /
0.79x), so ``seed_axis="auto"`` times both on the group's first update there and keeps the
faster (GPU / TPU: ``vmap``); the choice is written to each run dir's ``vectorized.json`` and
a resumed group uses it again, so its resume stays exact. The seeds' envs are stepped as a
batch with one policy call per step for all seeds
(:func:`taskrl.rollout.episodes.collect_episodes`); evaluation runs every seed's eval tasks in
one lockstep batch. Replays, trajectory caches, relabelers and numpy RNGs stay one per seed
(a :class:`~taskrl.trainers.hindsight.HindsightTrainer` each), and each seed draws from its
own RNGs in the order a single run does, so a seed's metrics equal those of ``taskrl train``
with that seed up to float rounding (the vmapped matmuls may round differently; with
``lax.map`` they are the single run's own program).

Each seed writes an ordinary run directory through :class:`taskrl.run.Run` (same config,
logs, checkpoints): ``taskrl report``, ``eval`` and ``resume`` work on each one alone, and
:func:`run_vectorized` (or :func:`resume_vectorized`) on existing directories resumes the
group exactly (each seed from its newest checkpoint; a seed that is ahead waits).
"""

from __future__ import annotations

import dataclasses
import json
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from taskrl.atomic import write_atomic
from taskrl.config import GHConfig, RunConfig, apply_overrides
from taskrl.errors import NonFiniteEnvError, TaskRLError
from taskrl.rollout.episodes import (
    collect_episodes,
    episode_metrics,
    has_step_metrics,
    run_episodes,
)
from taskrl.run import NonFiniteLossError, Run, read_metrics
from taskrl.stop import RunStopped, StopRequest
from taskrl.trainers.hindsight import HindsightTrainer

__all__ = ["VectorizedHindsight", "resume_vectorized", "run_vectorized"]


def _stack(trees: Sequence[Any]) -> Any:
    import jax
    import jax.numpy as jnp

    return jax.tree_util.tree_map(lambda *xs: jnp.stack(xs), *trees)


_UNSTACK: dict[int, Any] = {}


def _unstack(tree: Any, n: int) -> list[Any]:
    """The ``n`` slices of a stacked tree, in one XLA call."""
    import jax

    if n not in _UNSTACK:
        _UNSTACK[n] = jax.jit(lambda t: [_row(t, i) for i in range(n)])
    return _UNSTACK[n](tree)


def _row(tree: Any, i: int) -> Any:
    import jax

    return jax.tree_util.tree_map(lambda x: x[i], tree)


AXIS_FILE = "vectorized.json"
"""Per run dir: the seed axis its group's updates ran on (``{"seed_axis": "map" | "vmap",
"timed_s": {...}}``), read back when the group resumes."""
SEED_AXES = ("auto", "map", "vmap")
TUNE_ROUNDS = 2
"""Interleaved timed calls of each seed axis on the first update (after one compiling call)."""


def _persisted_axis(runs: Sequence[Run]) -> str | None:
    """The seed axis every run dir's :data:`AXIS_FILE` names, or None (missing, unreadable or
    not the same in all)."""
    found = set()
    for run in runs:
        try:
            found.add(json.loads((run.run_dir / AXIS_FILE).read_text())["seed_axis"])
        except (OSError, ValueError, KeyError, TypeError):
            return None
    return found.pop() if len(found) == 1 and found <= {"map", "vmap"} else None


def time_seed_axes(update_fns: dict[str, Any], states: Any, batches: dict[str, np.ndarray],
                   mask: np.ndarray, rounds: int = TUNE_ROUNDS) -> dict[str, float]:
    """Median seconds of one group update per seed axis on the real inputs (results dropped:
    the functions do not donate their inputs), after one compiling call each; calls
    interleaved so the axes share the machine's load."""
    import jax

    for fn in update_fns.values():
        jax.block_until_ready(fn(states, batches, mask))
    times: dict[str, list[float]] = {k: [] for k in update_fns}
    for _ in range(rounds):
        for name, fn in update_fns.items():
            t0 = time.perf_counter()
            jax.block_until_ready(fn(states, batches, mask))
            times[name].append(time.perf_counter() - t0)
    return {k: float(np.median(v)) for k, v in times.items()}


def _same_but_seed(a: RunConfig, b: RunConfig) -> bool:
    return dataclasses.replace(a, seed=0) == dataclasses.replace(b, seed=0)


class VectorizedHindsight:
    """Drives the :class:`~taskrl.run.Run` of each seed (hindsight trainers with one config
    but the seed) through the schedule of :meth:`taskrl.run.Run.train`, all seeds at once."""

    def __init__(self, runs: Sequence[Run], seed_axis: str = "auto") -> None:
        if not runs:
            raise TaskRLError("a vectorised group needs at least one run")
        self.runs = list(runs)
        self.trainers: list[HindsightTrainer] = []
        for run in self.runs:
            if not isinstance(run.trainer, HindsightTrainer):
                raise TaskRLError(f"{run.run_dir} is not a hindsight run: --vectorize trains "
                                  "hindsight presets only")
            if not _same_but_seed(run.config, self.runs[0].config):
                raise TaskRLError(f"{run.run_dir} has another config than "
                                  f"{self.runs[0].run_dir} (besides the seed): a vectorised "
                                  "group trains one config")
            self.trainers.append(run.trainer)
        seeds = [r.config.seed for r in self.runs]
        if len(set(seeds)) != len(seeds):
            raise TaskRLError(f"seeds {seeds} repeat; give each seed once")
        self.n = len(self.runs)
        self.agents = [t.agent for t in self.trainers]
        if seed_axis not in SEED_AXES:
            raise TaskRLError(f"seed_axis must be one of {', '.join(SEED_AXES)}, got "
                              f"{seed_axis!r}")
        import jax

        on_cpu = jax.default_backend() == "cpu"
        # The policy's seed axis is fixed (one small call per env step); the updates' is tuned.
        self._policy_out = self.agents[0].group_functions("auto")[1]
        if seed_axis == "auto":
            seed_axis = _persisted_axis(self.runs) or ("auto" if on_cpu else "vmap")
        self.seed_axis = seed_axis
        """The updates' seed axis: ``map``, ``vmap``, or ``auto`` until the first update has
        timed both (CPU)."""
        self._update = None
        if seed_axis != "auto":
            self._update = self.agents[0].group_functions(seed_axis)[0]
            self._record({})
        self.states = _stack([a.state for a in self.agents])
        self._synced = True
        self.failed: dict[int, str] = {}

    # ---- agent states -----------------------------------------------------------------
    def _sync(self) -> None:
        """Copy each seed's slice of the stacked state into its agent (for the relabelers'
        V(s, z), evaluation by a single run, checkpoints)."""
        if not self._synced:
            for agent, state in zip(self.agents, _unstack(self.states, self.n), strict=True):
                agent.state = state
            self._synced = True

    def _actions(self, obs: np.ndarray, tasks: np.ndarray, seeds: Sequence[int],
                 deterministic: bool, alive: np.ndarray | None = None) -> np.ndarray:
        """Actions of ``seeds`` for ``obs, tasks (len(seeds), M, dim)``: one policy call for
        every seed, then each seed's own :meth:`act_from` (its RNG draws exploration noise
        for its alive rows only, as a single run's ``act`` does). ``(len(seeds) * M, a)``."""
        n_rows = obs.shape[1]
        o = np.zeros((self.n, n_rows, obs.shape[-1]), np.float32)
        z = np.zeros((self.n, n_rows, tasks.shape[-1]), np.float32)
        o[list(seeds)], z[list(seeds)] = obs, tasks
        import jax

        out = jax.tree_util.tree_map(np.asarray, self._policy_out(self.states.actor, o, z))
        act_dim = self.trainers[0].family.action_space.shape[0]
        actions = np.zeros((len(seeds), n_rows, act_dim), np.float32)
        for row, i in enumerate(seeds):
            if alive is None or alive[row]:
                rng = None if deterministic else self.trainers[i].rng
                actions[row] = self.agents[i].act_from(_row(out, i), rng, deterministic)
        return actions.reshape(len(seeds) * n_rows, act_dim)

    # ---- one loop of every active seed ------------------------------------------------
    def train_loop(self, active: Sequence[int]) -> dict[int, dict[str, float]]:
        """Algorithm 3 for the seeds in ``active``: episodes until each has
        ``steps_per_loop`` steps (all seeds' envs stepped together), relabel and store per
        seed, then every seed's updates in one vmapped XLA call. Metrics per seed."""
        t0 = time.perf_counter()
        trajs: dict[int, list] = {i: [] for i in active}
        returns: dict[int, list[float]] = {i: [] for i in active}
        steps = dict.fromkeys(active, 0)
        playing = list(active)
        while playing:
            zs = [self.trainers[i].next_task() for i in playing]
            tasks = np.stack(zs)[:, None]

            def policy(obs: np.ndarray, alive: np.ndarray, seeds=tuple(playing),
                       tasks=tasks) -> np.ndarray:
                return self._actions(obs[:, None], tasks, seeds, False, alive)

            episodes = collect_episodes([self.trainers[i].family for i in playing], policy, zs)
            for i, (traj, ret) in zip(playing, episodes, strict=True):
                trajs[i].append(traj)
                returns[i].append(ret)
                steps[i] += len(traj)
            playing = [i for i in playing if steps[i] < self.trainers[i].config.steps_per_loop]
        t1 = time.perf_counter()
        self._sync()  # relabelers that need V(s, z) read each seed's current agent
        metrics: dict[int, dict[str, float]] = {}
        relabel_s: dict[int, float] = {}
        for i in active:
            t = time.perf_counter()
            metrics[i] = self.trainers[i].store(trajs[i], returns[i])
            relabel_s[i] = time.perf_counter() - t
        t2 = time.perf_counter()
        batches = {i: self.trainers[i].sample_batches() for i in active}
        due = [i for i in active if batches[i] is not None]
        if due:
            template = batches[due[0]]
            assert template is not None
            stacked = {k: np.stack([b[k] if (b := batches.get(i)) is not None
                                    else np.zeros_like(v) for i in range(self.n)])
                       for k, v in template.items()}
            mask = np.zeros(self.n, bool)
            mask[due] = True
            if self._update is None:
                self._tune(stacked, mask)
            self.states, out = self._update(self.states, stacked, mask)
            self._synced = False
            out = {k: np.asarray(v) for k, v in out.items()}
            for i in due:
                metrics[i].update({k: float(v[i]) for k, v in out.items()})
        t3 = time.perf_counter()
        for i in active:
            metrics[i].update({"time/collect_s": t1 - t0, "time/relabel_s": relabel_s[i],
                               "time/update_s": t3 - t2})
        return metrics

    def evaluate(self, seeds: Sequence[int]) -> dict[int, dict[str, Any]]:
        """:meth:`HindsightTrainer.evaluate` of ``seeds``, all their eval episodes in one
        lockstep batch with one policy call per step."""
        if not seeds:
            return {}
        trainers = [self.trainers[i] for i in seeds]
        for t in trainers:
            t.reset_eval_envs()
        tasks = np.stack([np.asarray(t.eval_tasks, np.float32) for t in trainers])
        envs = [env for t in trainers for env in t._eval_envs]
        m, obs_dim = tasks.shape[1], trainers[0].family.observation_space.shape[0]

        def policy(obs: np.ndarray, first: np.ndarray) -> np.ndarray:
            return self._actions(obs.reshape(len(seeds), m, obs_dim), tasks, seeds, True)

        flat = tasks.reshape(-1, tasks.shape[-1])
        metrics: dict[str, np.ndarray] = {}
        if getattr(envs[0], "batch_dynamics", False):  # the point families: one array step
            returns = envs[0].batch_returns(flat, lambda obs: policy(obs, None))
        else:
            ep = run_episodes(envs, policy, options=[{"task": z} for z in flat],
                              keep_transitions=has_step_metrics(envs[0]))
            returns = ep.returns
            metrics = episode_metrics(envs[0], ep.transitions, flat)
        returns = returns.reshape(len(seeds), m)
        return {i: HindsightTrainer.eval_result(r, {k: v.reshape(len(seeds), m)[j]
                                                    for k, v in metrics.items()})
                for j, (i, r) in enumerate(zip(seeds, returns, strict=True))}

    # ---- the schedule of Run.train, per seed ------------------------------------------
    def _evaluate_and_log(self, writers: list[Any], rows: dict[int, dict[str, Any]]) -> None:
        results = self.evaluate(sorted(rows))
        for i, row in rows.items():
            trainer, result = self.trainers[i], results[i]
            trainer.evaluate = lambda result=result: result  # type: ignore[method-assign]
            try:  # Run's own logging of an evaluation, with this batch's result
                self.runs[i]._evaluate_and_log(writers[i], row)
            finally:
                del trainer.evaluate

    def _tune(self, batches: dict[str, np.ndarray], mask: np.ndarray) -> None:
        """Time both seed axes on the first update and keep the faster (module docstring);
        write the choice to every run dir's :data:`AXIS_FILE`."""
        fns = {axis: self.agents[0].group_functions(axis)[0] for axis in ("map", "vmap")}
        timed = time_seed_axes(fns, self.states, batches, mask)
        self.seed_axis = min(timed, key=timed.get)
        self._update = fns[self.seed_axis]
        self._record(timed)
        print(f"vectorised updates on {self.seed_axis} (one group update: "
              + ", ".join(f"{k} {v:.3f} s" for k, v in timed.items()) + ")",
              file=sys.stderr, flush=True)

    def _record(self, timed: dict[str, float]) -> None:
        """Write :attr:`seed_axis` (and the timings that chose it) to every run dir."""
        record = json.dumps({"seed_axis": self.seed_axis,
                             "timed_s": {k: round(v, 4) for k, v in timed.items()}})
        for run in self.runs:
            write_atomic(run.run_dir / AXIS_FILE, record + "\n")

    def train(self, progress: bool = False) -> list[Path]:
        """Train every seed to its ``total_steps``: per seed the rows, evaluations and
        checkpoints of :meth:`taskrl.run.Run.train`. A seed whose loss or env turns
        non-finite stops (keeping its last good checkpoint) while the others go on; the
        error then names it."""
        from tensorboardX import SummaryWriter
        from tqdm import tqdm

        writers = [SummaryWriter(str(r.run_dir / "tb"), purge_step=r.trainer.env_steps or None)
                   for r in self.runs]
        total = sum(r.config.total_steps for r in self.runs)
        bar = tqdm(total=total, initial=sum(t.env_steps for t in self.trainers), unit="step",
                   disable=not progress, dynamic_ncols=True,
                   desc=f"{self.runs[0].config.preset} x{self.n}")
        try:
            with StopRequest() as stop:
                self._schedule(writers, bar, stop)
        finally:
            bar.close()
            for w in writers:
                w.close()
            for run in self.runs:
                run.close()  # the run dirs' locks
        for run in self.runs:
            run._plot()
        if self.failed:
            raise TaskRLError("; ".join(f"{self.runs[i].run_dir}: {why}"
                                        for i, why in sorted(self.failed.items())))
        return [r.run_dir for r in self.runs]

    def _schedule(self, writers: list[Any], bar: Any, stop: StopRequest | None = None) -> None:
        first = {i: {"env_steps": 0, "loop": 0} for i, (r, t) in
                 enumerate(zip(self.runs, self.trainers, strict=True))
                 if t.env_steps == 0 and not read_metrics(r.run_dir)}
        self._evaluate_and_log(writers, first)
        while True:
            active = [i for i, t in enumerate(self.trainers)
                      if t.env_steps < t.config.total_steps and i not in self.failed]
            if not active:
                return
            before = {i: self.trainers[i].env_steps for i in active}
            try:
                metrics = self.train_loop(active)
            except NonFiniteEnvError as exc:  # which seed's env is in the message
                for i in active:
                    self.failed[i] = (f"{exc} (training after env step {before[i]}); the run "
                                      f"stopped and {self.runs[i]._kept()}")
                return
            evals: dict[int, dict[str, Any]] = {}
            for i in active:
                run, tr, cfg = self.runs[i], self.trainers[i], self.trainers[i].config
                try:
                    run._check_finite(metrics[i])
                except NonFiniteLossError as exc:
                    self.failed[i] = str(exc)
                    continue
                row: dict[str, Any] = {"env_steps": tr.env_steps, "loop": tr.loops, **metrics[i]}
                done = tr.env_steps >= cfg.total_steps
                if done or tr.env_steps // cfg.eval_every > before[i] // cfg.eval_every:
                    evals[i] = row
                else:
                    run._log(writers[i], row)
            try:
                self._evaluate_and_log(writers, evals)
            except NonFiniteEnvError as exc:
                for i in evals:
                    self.failed[i] = f"{exc} (evaluation after env step {before[i]})"
                return
            self._sync()
            stopping = stop is not None and stop.requested
            saved = {}
            for i in active:
                tr, cfg = self.trainers[i], self.trainers[i].config
                if i in self.failed:
                    continue
                if (stopping or tr.env_steps >= cfg.total_steps
                        or tr.env_steps // cfg.checkpoint_every > before[i] // cfg.checkpoint_every):
                    saved[i] = self.runs[i].save()
                bar.update(tr.env_steps - before[i])
            if stopping and saved:  # a stop signal: every seed checkpointed at this loop's end
                first = min(saved)
                raise RunStopped(self.runs[first].run_dir.parent, stop.signame,
                                 self.trainers[first].env_steps,
                                 f"{len(saved)} checkpoints ({saved[first].name}, ...)",
                                 resume="taskrl sweep --resume SWEEP_DIR (or resume_vectorized)")


def _resolve(preset_or_config: str | RunConfig,
             overrides: dict[str, Any] | Sequence[str] | None) -> GHConfig:
    from taskrl.presets import get_preset

    config = (get_preset(preset_or_config) if isinstance(preset_or_config, str)
              else preset_or_config)
    if isinstance(overrides, dict):
        def text(v: Any) -> str:
            if isinstance(v, bool):
                return "true" if v else "false"
            if isinstance(v, (tuple, list)):
                return ",".join(map(str, v))
            return str(v)

        items = [f"{k}={text(v)}" for k, v in overrides.items()]
    else:
        items = list(overrides or [])
    config = apply_overrides(config, items) if items else config.validate()
    if not isinstance(config, GHConfig):
        raise TaskRLError(f"--vectorize trains hindsight presets only; {config.preset!r} is "
                          f"algo={config.algo} (drop --vectorize)")
    return config


def run_vectorized(preset_or_config: str | RunConfig, seeds: Sequence[int], sweep_dir: Path,
                   overrides: dict[str, Any] | Sequence[str] | None = None, *,
                   run_dirs: Sequence[Path] | None = None, progress: bool = False,
                   seed_axis: str = "auto") -> list[Path]:
    """Train ``seeds`` of one hindsight preset (or config) with ``overrides`` (``{key:
    value}`` or ``["key=value", ...]``, validated as ``taskrl train`` does) as one vectorised
    program; returns the run dirs, one per seed (default ``sweep_dir/seed<s>``). Dirs that
    already hold a run with this config are resumed (exactly), so calling it again after a
    kill continues the group; a dir holding another config is a one-line error.
    ``seed_axis``: how the seeds' updates share the XLA call (``map``, ``vmap``, or ``auto``:
    the faster of the two on this machine, timed on the first update; module docstring)."""
    config = _resolve(preset_or_config, overrides)
    seeds = [int(s) for s in seeds]
    if len(set(seeds)) != len(seeds) or not seeds:
        raise TaskRLError(f"--seeds must list distinct seeds, got {seeds}")
    dirs = ([Path(d) for d in run_dirs] if run_dirs is not None
            else [Path(sweep_dir) / f"seed{s}" for s in seeds])
    if len(dirs) != len(seeds):
        raise TaskRLError(f"{len(seeds)} seeds need {len(seeds)} run dirs, got {len(dirs)}")
    runs: list[Run] = []
    for seed, run_dir in zip(seeds, dirs, strict=True):
        cfg = dataclasses.replace(config, seed=seed).validate()
        if (run_dir / "config.yaml").is_file():
            run = Run.resume(run_dir)
            if run.config != cfg:
                raise TaskRLError(f"{run_dir} holds a run with another config; pick another "
                                  "sweep dir (or the same overrides)")
        else:
            run = Run.create(cfg, run_dir)
        runs.append(run)
    return VectorizedHindsight(runs, seed_axis).train(progress=progress)


def resume_vectorized(run_dirs: Sequence[Path], progress: bool = False,
                      seed_axis: str = "auto") -> list[Path]:
    """Resume the runs in ``run_dirs`` (hindsight runs of one config but the seed, e.g. those
    :func:`run_vectorized` wrote) as one vectorised group; each from its newest checkpoint."""
    runs = [Run.resume(Path(d)) for d in run_dirs]
    return VectorizedHindsight(runs, seed_axis).train(progress=progress)
