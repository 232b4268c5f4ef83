"""The Ray backend: each trial an ordinary taskrl run inside a Ray actor, anywhere on a cluster.

Ray core, not Ray Tune: a trial is already a complete run (``taskrl train`` / ``taskrl resume``
with its own run directory, checkpoints and exact resume), so the backend needs only placement
(one actor with ``cpus_per_trial`` CPUs per trial), a way to bring files home, and failure
detection — not Tune's trial directories, checkpoint API, searchers or its extra dependencies.

How a trial runs (one *attempt*):

1. The driver creates a :class:`TrialWorker` actor (``num_cpus=cpus_per_trial``, no Ray-level
   restarts) and calls ``start`` with the trial's run directory *as the driver has it* (empty
   for a new run; config, logs and checkpoints for a retry). The actor writes it to a scratch
   directory on its node (``$TASKRL_RAY_SCRATCH`` or the system temp dir) and starts the
   ordinary ``python -m taskrl.cli train|resume`` process there (SIGKILLed if the actor dies).
2. Every ``poll_interval`` the driver calls ``sync``: the actor returns the process's exit code
   (read *before* the files, so a finished trial's last sync is complete), every file that
   changed since the previous sync (the append-only logs — ``*.jsonl``, TensorBoard events —
   as the bytes appended), the list of files present (checkpoints pruned on the node are
   deleted at home) and the new log output. Checkpoints are listed and read before the logs,
   so the driver's copy never holds a checkpoint newer than its metrics rows.
3. Results come home: the driver writes those files into the trial's run dir under the sweep
   dir on the launching machine, whichever node ran the trial; nothing needs a shared disk.

Fault tolerance: when an actor's node or process dies (a Ray error from ``start`` / ``sync``,
or the run's process killed by a signal) the trial is started again — up to ``max_retries``
times — from the driver's copy, as ``taskrl resume`` when a ``config.yaml`` had come home
(``Run.resume`` restores the newest good checkpoint and cuts the logs back to it, so the final
metrics equal an uninterrupted run's) and as a new run otherwise. A run that exits with an
error of its own (exit code > 0) is not retried: it would fail the same way again.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections import deque
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Self

from taskrl.atomic import TMP_SUFFIX, write_atomic
from taskrl.errors import TaskRLError
from taskrl.runlock import LOCK_NAME, RunLock
from taskrl.sweeps.base import (
    PollingBackend,
    SweepProgress,
    Trial,
    TrialResult,
    TrialState,
    die_with_parent,
    latest_metrics,
    stop_pending,
    stopped_by_signal,
    stopped_note,
)

RUN_DIR = "\0RUN_DIR\0"
"""Stands for the node-local run directory in the command line a :class:`TrialWorker` gets."""

INSTALL_HINT = "pip install 'taskrl[ray]'"


def import_ray() -> Any:
    """``ray``, or a one-line error that says how to install it."""
    try:
        import ray
    except ImportError:
        raise TaskRLError(f"--backend ray needs Ray, which is not installed: {INSTALL_HINT} "
                          "(or use --backend local)") from None
    return ray


def _append_only(rel: str) -> bool:
    """Files taskrl only ever appends to (or replaces by a new file, as ``Run.resume`` does)."""
    name = rel.rsplit("/", 1)[-1]
    return name.endswith(".jsonl") or "tfevents" in name


def _files(run_dir: Path) -> list[str]:
    """Relative paths of a run dir's complete files: checkpoints first (see the module
    docstring), temporary files and the one-writer lock (each side holds its own) left out."""
    if not run_dir.is_dir():
        return []
    rels = [p.relative_to(run_dir).as_posix() for p in run_dir.rglob("*") if p.is_file()]
    rels = [r for r in rels if not r.endswith(TMP_SUFFIX) and r != LOCK_NAME]
    return sorted(rels, key=lambda r: (not r.startswith("checkpoints/"), r))


class TrialWorker:
    """The Ray actor that runs one attempt of a trial on its node (module docstring)."""

    def __init__(self, scratch: str | None = None) -> None:
        base = scratch or os.environ.get("TASKRL_RAY_SCRATCH") or None
        if base:
            os.makedirs(base, exist_ok=True)
        self.root = Path(tempfile.mkdtemp(prefix="taskrl-trial-", dir=base))
        self.run_dir = self.root / "run"
        self.log_path = self.root / "trial.log"
        self.proc: subprocess.Popen | None = None
        self.sent: dict[str, tuple[int, int, int]] = {}
        self.log_sent = 0

    def _stamp(self, path: Path) -> tuple[int, int, int]:
        st = path.stat()
        return st.st_ino, st.st_size, st.st_mtime_ns

    def start(self, files: dict[str, bytes], argv: list[str],
              env: dict[str, str | None]) -> str:
        """Lay out the run dir from ``files``, start ``argv`` (``RUN_DIR`` replaced; a first
        element of None: this node's Python) and return where it runs."""
        for rel, data in files.items():
            write_atomic(self.run_dir / rel, data, fsync=False)
        self.sent = {rel: self._stamp(self.run_dir / rel) for rel in files}
        argv = [sys.executable if a is None else a.replace(RUN_DIR, str(self.run_dir))
                for a in argv]
        environ = dict(os.environ)
        for key, value in env.items():
            if value is None:
                environ.pop(key, None)
            else:
                environ[key] = value
        environ["PYTHONUNBUFFERED"] = "1"
        with open(self.log_path, "ab") as log:
            self.proc = subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=log,
                                         stderr=subprocess.STDOUT, env=environ, cwd=self.root,
                                         preexec_fn=die_with_parent)  # noqa: PLW1509
        import ray

        return f"{socket.gethostname()}/{ray.get_runtime_context().get_node_id()[:8]}"

    def sync(self) -> tuple[int | None, dict[str, tuple[str, bytes]], list[str], bytes]:
        """(exit code or None, {rel: ("w" whole | "a" appended, bytes)} changed since the last
        sync, files present, new log output)."""
        assert self.proc is not None
        code = self.proc.poll()  # before the files: if it has exited, they are final
        changed: dict[str, tuple[str, bytes]] = {}
        present: list[str] = []
        for rel in _files(self.run_dir):
            path = self.run_dir / rel
            try:
                ino, size, mtime = self._stamp(path)
                old = self.sent.get(rel)
                present.append(rel)
                if old == (ino, size, mtime):
                    continue
                if old is not None and old[0] == ino and size >= old[1] and _append_only(rel):
                    with open(path, "rb") as f:
                        f.seek(old[1])
                        data = f.read()
                    changed[rel] = ("a", data)
                    self.sent[rel] = (ino, old[1] + len(data), mtime)
                else:
                    data = path.read_bytes()
                    changed[rel] = ("w", data)
                    self.sent[rel] = (ino, len(data), mtime)
            except FileNotFoundError:  # pruned or replaced between listing and reading
                if rel in present:
                    present.remove(rel)
                changed.pop(rel, None)
                self.sent.pop(rel, None)
        log = b""
        with contextlib.suppress(FileNotFoundError), open(self.log_path, "rb") as f:
            f.seek(self.log_sent)
            log = f.read()
            self.log_sent += len(log)
        return code, changed, present, log

    def signal(self, signum: int) -> None:
        """Pass a stop signal on to the run's process (it checkpoints and exits, status 75)."""
        if self.proc is not None and self.proc.poll() is None:
            self.proc.send_signal(signum)

    def stop(self) -> None:
        """Stop the run's process (if still running) and remove the scratch dir."""
        if self.proc is not None and self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        shutil.rmtree(self.root, ignore_errors=True)


@dataclass
class _Attempt:
    result: TrialResult
    actor: Any
    ref: Any  # the outstanding start / sync call (None: the next sync is due at the next poll)
    started: bool
    t0: float
    asked: float = 0.0  # when ``ref`` was issued (a call unanswered for sync_timeout: lost)


@contextlib.contextmanager
def _quiet_stderr() -> Iterator[Path]:
    """Send file descriptor 2 (Ray's C++ warnings included) to a temporary file meanwhile."""
    with tempfile.NamedTemporaryFile(prefix="taskrl-ray-", suffix=".log", delete=False) as tmp:
        path = Path(tmp.name)
    sys.stderr.flush()
    saved = os.dup(2)
    fd = os.open(path, os.O_WRONLY | os.O_APPEND)
    os.dup2(fd, 2)
    os.close(fd)
    try:
        yield path
    finally:
        sys.stderr.flush()
        os.dup2(saved, 2)
        os.close(saved)


def _last_line(text: str) -> str:
    lines = [ln.strip() for ln in text.splitlines() if ln.strip()]
    return lines[-1][:300] if lines else ""


class RayBackend(PollingBackend):
    """Trials as Ray actors on a Ray cluster (module docstring).

    ``address``: an existing cluster (``host:port`` of its head, or ``auto``); its token goes
    the way Ray reads it — the file ``RAY_AUTH_TOKEN_PATH`` names, ``RAY_AUTH_TOKEN`` or
    ``~/.ray/auth_token``; a wrong or missing one is a one-line error. Without it a local Ray
    is started with ``num_cpus`` CPUs (default: this machine's) and no dashboard, and stopped
    at the end. ``jobs``: trials running at once at most (default: as many as the cluster's
    CPUs fit); ``cpus_per_trial``: Ray CPUs each trial reserves; ``max_retries``: restarts of a
    trial whose node or process died; ``poll_interval``: seconds between syncs."""

    name = "ray"

    def __init__(self, jobs: int | None = None, address: str | None = None,
                 cpus_per_trial: float = 1.0, max_retries: int = 3, poll_interval: float = 1.0,
                 num_cpus: int | None = None, python: str | None = None,
                 sync_timeout: float | None = None) -> None:
        if jobs is not None and int(jobs) < 1:
            raise TaskRLError(f"--jobs must be at least 1, got {jobs}")
        if cpus_per_trial <= 0:
            raise TaskRLError(f"--cpus-per-trial must be positive, got {cpus_per_trial}")
        if max_retries < 0:
            raise TaskRLError(f"max_retries must be >= 0, got {max_retries}")
        self.jobs = None if jobs is None else int(jobs)
        self.address = address
        self.cpus_per_trial = float(cpus_per_trial)
        self.max_retries = int(max_retries)
        self.poll_interval = poll_interval
        self.num_cpus = num_cpus
        self.python = python  # None: each node's own interpreter
        self._ray: Any = None
        self._owns_ray = False
        self._actor_cls: Any = None
        self._order: list[str] = []
        self._results: dict[str, TrialResult] = {}
        self._attempt_trial: dict[str, Trial] = {}
        self._pending: deque[TrialResult] = deque()
        self._running: dict[str, _Attempt] = {}
        self._changed: list[TrialResult] = []
        self._fail_fast = False
        self._interrupted: int | None = None
        self._locks: dict[str, RunLock] = {}
        """The home run dir's lock of every trial between its first start and its end: the
        driver is that dir's one writer (a `taskrl resume` of it meanwhile is refused)."""
        env_timeout = os.environ.get("TASKRL_RAY_SYNC_TIMEOUT")
        self.sync_timeout = float(sync_timeout if sync_timeout is not None
                                  else env_timeout or 300.0)
        """Seconds a start / sync call may stay unanswered before its attempt counts as lost
        (a hung or partitioned node) and the trial is retried."""

    # ---- connection ---------------------------------------------------------------------
    def connect(self) -> None:
        """Connect to (or start) Ray now; ``submit`` does it otherwise. A cluster that refuses
        the connection (token) or cannot be reached is a one-line :class:`TaskRLError`."""
        if self._ray is not None:
            return
        ray = import_ray()
        os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
        if not ray.is_initialized():
            kwargs: dict[str, Any] = {"log_to_driver": False, "logging_level": "ERROR"}
            if self.address is None:
                cpus = self.num_cpus or os.cpu_count() or 1
                if self.jobs is not None:
                    cpus = min(cpus, max(1, int(-(-self.jobs * self.cpus_per_trial // 1))))
                cpus = max(cpus, int(-(-self.cpus_per_trial // 1)))
                kwargs.update(num_cpus=cpus, include_dashboard=False,
                              object_store_memory=256 * 2**20)
            where = self.address or "a new local Ray"
            with _quiet_stderr() as err:
                try:
                    # "local": always a new Ray, never one that RAY_ADDRESS or
                    # /tmp/ray/ray_current_cluster names (another sweep's, a user's)
                    ray.init(address=self.address or "local", **kwargs)
                except Exception as exc:  # noqa: BLE001 - Ray raises many kinds; all one line
                    detail = (_last_line(str(exc)) or _last_line(err.read_text()))
                    detail = detail.split(". ")[0].removeprefix("RPC error: ")
                    err.unlink(missing_ok=True)
                    if isinstance(exc, getattr(ray.exceptions, "AuthenticationError", ())):
                        raise TaskRLError(
                            f"Ray cluster {where} refused the connection: authentication token "
                            f"missing or wrong ({detail}); put the cluster's token (`ray "
                            "get-auth-token` on its head node) in the file RAY_AUTH_TOKEN_PATH "
                            "names, or in ~/.ray/auth_token") from None
                    raise TaskRLError(f"cannot connect to {where}: {type(exc).__name__}: "
                                      f"{detail}; check --address and that the cluster is up"
                                      ) from None
            err.unlink(missing_ok=True)
            self._owns_ray = True
        self._ray = ray
        self._actor_cls = ray.remote(TrialWorker).options(
            num_cpus=self.cpus_per_trial, max_restarts=0, max_task_retries=0)

    def close(self) -> None:
        """Stop running trials; shut down the local Ray this backend started."""
        if self._running or self._pending:
            self.cancel()
        if self._ray is not None and self._owns_ray:
            self._ray.shutdown()
        self._ray, self._owns_ray = None, False

    # ---- the SweepBackend protocol ------------------------------------------------------
    def submit(self, trials: Iterable[Trial]) -> None:
        for trial in trials:
            if trial.name in self._results:
                raise TaskRLError(f"trial {trial.name!r} submitted twice; give trials unique names")
            result = TrialResult(trial)
            self._order.append(trial.name)
            self._results[trial.name] = result
            self._attempt_trial[trial.name] = trial
            self._pending.append(result)
        self.connect()
        self._start_queued()

    def poll(self) -> SweepProgress:
        self._collect()
        if self._fail_fast and any(r.state is TrialState.FAILED for r in self._results.values()):
            self.cancel()
        else:
            self._start_queued()
        return self._progress()

    def interrupt(self, signum: int) -> None:
        """Pass a stop signal on to every running trial's process, wherever it runs; their
        checkpoints come home with the last syncs (:meth:`SweepBackend.interrupt`)."""
        self._interrupted = signum
        stop_pending(self._pending, self._changed)
        for r in self._pending:
            self._unlock(r)
        self._pending.clear()
        for att in self._running.values():
            with contextlib.suppress(Exception):
                att.actor.signal.remote(signum)

    def cancel(self) -> None:
        while self._pending:
            r = self._pending.popleft()
            r.state, r.error = TrialState.FAILED, "cancelled before it started"
            self._unlock(r)
            self._changed.append(r)
        for name, att in list(self._running.items()):
            del self._running[name]
            self._end(att)
            r = att.result
            r.state, r.error = TrialState.FAILED, "cancelled" + self._where_log(r)
            self._unlock(r)
            self._changed.append(r)

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ---- internals ----------------------------------------------------------------------
    def _where_log(self, r: TrialResult) -> str:
        return f"; see {r.trial.log}" if r.trial.log is not None else ""

    def _argv(self, trial: Trial) -> list[Any]:
        local = replace(trial, run_dir=Path(RUN_DIR), log=None, name=trial.name)
        if trial.command is not None:
            return [a.replace(str(trial.run_dir), RUN_DIR) for a in trial.command]
        argv: list[Any] = local.argv(python="\0PY\0")
        return [self.python if a == "\0PY\0" else a for a in argv]

    def _unlock(self, r: TrialResult) -> None:
        lock = self._locks.pop(r.trial.name, None)
        if lock is not None:
            lock.release()

    def _start_queued(self) -> None:
        while self._pending and (self.jobs is None or len(self._running) < self.jobs):
            r = self._pending.popleft()
            trial = self._attempt_trial[r.trial.name]
            run_dir = r.trial.run_dir
            if r.trial.name not in self._locks:
                try:
                    self._locks[r.trial.name] = RunLock(run_dir).acquire()
                except TaskRLError as exc:
                    r.state, r.error = TrialState.FAILED, str(exc)
                    self._changed.append(r)
                    continue
            files = {rel: (run_dir / rel).read_bytes() for rel in _files(run_dir)}
            env = {"OMP_NUM_THREADS": os.environ.get("OMP_NUM_THREADS")}
            actor = self._actor_cls.remote()
            ref = actor.start.remote(files, self._argv(trial), env)
            r.attempts += 1
            now = time.time()
            self._running[r.trial.name] = _Attempt(r, actor, ref, False, now, now)

    def _collect(self) -> None:
        """Handle every start / sync call that has returned; issue the next sync."""
        ray = self._ray
        if not self._running:
            return
        by_ref = {a.ref: a for a in self._running.values() if a.ref is not None}
        # fetch_local=False: whether a call has returned, not whether its (maybe large) reply
        # has been copied here: waiting for that copy from a node that stopped answering
        # would block the driver, timeout or not
        ready, waiting = (ray.wait(list(by_ref), num_returns=len(by_ref), timeout=0,
                                   fetch_local=False) if by_ref else ([], []))
        now = time.time()
        for ref in waiting:  # a node that stopped answering: the attempt is lost
            att = by_ref[ref]
            if now - att.asked > self.sync_timeout:
                # Its process may still run there, writing its own scratch dir: nothing of it
                # comes home again (only current attempts are synced), so the retry is the one
                # writer of the trial's run dir.
                self._lost(att, f"no answer for {now - att.asked:.0f} s (sync_timeout "
                                f"{self.sync_timeout:g} s)", graceful=False)
        for ref in ready:
            att = by_ref[ref]
            r = att.result
            try:
                value = self._get(ref)
            except (ray.exceptions.RayError, TimeoutError) as exc:
                self._lost(att, f"{type(exc).__name__}: {_last_line(str(exc))}",
                           graceful=not isinstance(exc, TimeoutError))
                continue
            if not att.started:
                att.started, r.node, r.state = True, value, TrialState.RUNNING
                r.note = None
                self._changed.append(r)
                self._log(r, f"--- attempt {r.attempts} on {value} ---\n".encode())
                att.ref = None
                continue
            code, changed, present, log = value
            self._apply(r, changed, present, log)
            if code is None:
                att.ref = None
                continue
            del self._running[r.trial.name]
            self._end(att)
            r.returncode, r.wall_s = code, time.time() - att.t0
            r.env_steps, r.eval_return = latest_metrics(r.trial.run_dir)
            if code == 0:
                r.state = TrialState.DONE
                self._unlock(r)
                self._changed.append(r)
            elif stopped_by_signal(code, self._interrupted):
                r.state, r.error = TrialState.STOPPED, stopped_note(code)
                self._unlock(r)
                self._changed.append(r)
            elif code < 0 and self._interrupted is None:
                self._retry_or_fail(r, f"its process was killed by signal {-code}")
            else:
                r.state = TrialState.FAILED
                r.error = f"exit code {code}" + self._where_log(r)
                self._unlock(r)
                self._changed.append(r)
        for att in self._running.values():  # one sync per running trial per poll
            if att.ref is None:
                att.ref, att.asked = att.actor.sync.remote(), time.time()

    def _get(self, ref: Any) -> Any:
        """``ray.get(ref)``, given up after ``sync_timeout`` s (TimeoutError). A reply stored on
        a node that stopped answering is pulled from there, and that pull ignores ``ray.get``'s
        own timeout: it runs in a daemon thread the driver stops waiting for."""
        box: dict[str, Any] = {}

        def fetch() -> None:
            try:
                box["value"] = self._ray.get(ref)
            except BaseException as exc:  # noqa: BLE001 - handed to the caller
                box["error"] = exc

        t = threading.Thread(target=fetch, name="taskrl-ray-get", daemon=True)
        t.start()
        t.join(self.sync_timeout)
        if t.is_alive():
            raise TimeoutError(f"its reply could not be fetched in {self.sync_timeout:g} s")
        if "error" in box:
            raise box["error"]
        return box["value"]

    def _apply(self, r: TrialResult, changed: dict[str, tuple[str, bytes]], present: list[str],
               log: bytes) -> None:
        """Bring a sync's files home (see the module docstring)."""
        run_dir = r.trial.run_dir
        for rel, (mode, data) in changed.items():
            path = run_dir / rel
            if mode == "a" and path.is_file():
                with open(path, "ab") as f:
                    f.write(data)
            else:
                write_atomic(path, data, fsync=False)
        keep = set(present)
        for rel in _files(run_dir):
            if rel not in keep:
                (run_dir / rel).unlink(missing_ok=True)
        if log:
            self._log(r, log)
        if changed:
            r.env_steps, r.eval_return = latest_metrics(run_dir)

    def _log(self, r: TrialResult, data: bytes) -> None:
        if r.trial.log is not None:
            r.trial.log.parent.mkdir(parents=True, exist_ok=True)
            with open(r.trial.log, "ab") as f:
                f.write(data)

    def _lost(self, att: _Attempt, why: str, graceful: bool = True) -> None:
        self._running.pop(att.result.trial.name, None)
        self._end(att, graceful)
        self._retry_or_fail(att.result, f"lost its Ray worker ({why})")

    def _retry_or_fail(self, r: TrialResult, why: str) -> None:
        if r.attempts > self.max_retries or self._interrupted is not None:
            r.state = TrialState.FAILED
            r.error = (f"{why}; gave up after {r.attempts} attempts" if self._interrupted is None
                       else f"{why} while the sweep was stopping") + self._where_log(r)
            self._unlock(r)
            self._changed.append(r)
            return
        resume = (r.trial.run_dir / "config.yaml").is_file() and r.trial.command is None
        if resume:
            self._attempt_trial[r.trial.name] = Trial(
                run_dir=r.trial.run_dir, resume=True, log=r.trial.log, name=r.trial.name)
            how = "resuming from its last checkpoint"
        else:
            self._unlock(r)  # not the lock file of a removed dir: a new one for the new start
            shutil.rmtree(r.trial.run_dir, ignore_errors=True)
            self._attempt_trial[r.trial.name] = r.trial
            how = "starting it again"
        r.state, r.node = TrialState.PENDING, None
        r.note = f"{why}; {how} (attempt {r.attempts + 1} of at most {self.max_retries + 1})"
        self._log(r, f"--- {r.note} ---\n".encode())
        self._changed.append(r)
        self._pending.appendleft(r)

    def _end(self, att: _Attempt, graceful: bool = True) -> None:
        """Stop an attempt's actor (its scratch dir removed where its node still lives);
        ``graceful=False`` (an actor that stopped answering): kill it without asking."""
        ray = self._ray
        if graceful:
            with contextlib.suppress(Exception):
                ray.get(att.actor.stop.remote(), timeout=15)
        with contextlib.suppress(Exception):
            ray.kill(att.actor)

