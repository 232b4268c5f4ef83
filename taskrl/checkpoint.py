"""Atomic checkpoints as ``.npz`` arrays plus a JSON header: loading never executes code.

Key layout every trainer writes (helpers below, so it is defined once):

* ``agent/0000``, ``agent/0001``, ...: the agent's state leaves (:func:`leaves_to_arrays`);
* ``sampler/obs``, ``sampler/ep_returns``, ``sampler/task_ids`` and ``env/0000``, ...: the
  sampler's current observations, running returns, task ids and every env's mid-episode
  snapshot (:meth:`taskrl.rollout.sampler.SharedMemorySampler.state_arrays`);
* ``<part>/<name>``: any other named state dict (``replay/...``, ``buffer/...``), via
  :func:`prefixed` / :func:`unprefixed`.
"""

from __future__ import annotations

import json
import re
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from taskrl.atomic import write_atomic
from taskrl.errors import TaskRLError

_META_KEY = "__meta_json__"
AGENT_PREFIX = "agent"
SAMPLER_PREFIX = "sampler"
ENV_PREFIX = "env"
_NAME = re.compile(r"ckpt_(\d{10})\.npz$")


def save_checkpoint(path: Path, arrays: dict[str, np.ndarray], meta: dict[str, Any]) -> None:
    """Write ``arrays`` and ``meta`` to ``path`` atomically (temporary file, fsync, rename)."""
    payload = dict(arrays)
    payload[_META_KEY] = np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8)
    write_atomic(path, lambda f: np.savez(f, **payload))


def load_checkpoint(path: Path) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """Read a checkpoint written by :func:`save_checkpoint` (``allow_pickle=False``)."""
    try:
        with np.load(path, allow_pickle=False) as data:
            if not hasattr(data, "files"):
                raise ValueError("not an .npz archive")
            if _META_KEY not in data.files:
                raise ValueError("no header (not written by taskrl)")
            arrays = {k: data[k] for k in data.files if k != _META_KEY}
            meta = json.loads(bytes(data[_META_KEY]).decode())
    except Exception as exc:  # BadZipFile, EOFError, zlib, JSON, ...: a damaged file
        why = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise CheckpointError(f"cannot read checkpoint {path}: {why}", reason=why) from exc
    if not isinstance(meta, dict):
        why = "its header is not a mapping"
        raise CheckpointError(f"cannot read checkpoint {path}: {why}", reason=why)
    return arrays, meta


class CheckpointError(TaskRLError):
    """A checkpoint that cannot be read, or does not fit the trainer it should restore."""

    def __init__(self, message: str, reason: str = "") -> None:
        super().__init__(message)
        self.reason = reason or message


def verify_checkpoint(path: Path, template: dict[str, np.ndarray],
                      template_meta: dict[str, Any],
                      upgrade: Callable[[dict[str, np.ndarray]], dict[str, np.ndarray]]
                      | None = None) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """Load ``path`` and check it against a trainer's own state: the header's counters (its
    ``env_steps`` equal to the step in the file name), the array names, and every array's
    shape and dtype (``env/*`` snapshots: dtype only, their size can follow the env's state).
    ``upgrade``: applied to the arrays first (a trainer's conversion of an older layout, e.g.
    ``VMPOTrainer.upgrade_checkpoint_arrays``). Returns what :func:`load_checkpoint` returns
    (upgraded); raises :class:`CheckpointError` saying what does not fit."""
    name = Path(path).name
    try:
        arrays, meta = load_checkpoint(path)
    except CheckpointError as exc:
        raise CheckpointError(f"{name}: unreadable ({exc.reason})") from exc
    if upgrade is not None:
        arrays = upgrade(arrays)

    def bad(why: str) -> CheckpointError:
        return CheckpointError(f"{name}: {why}")

    trainer = meta.get("trainer")
    if not isinstance(trainer, dict) or not set(template_meta) <= set(trainer):
        raise bad("its header lacks the trainer's counters")
    steps = trainer.get("env_steps")
    match = _NAME.search(name)
    if isinstance(steps, bool) or not isinstance(steps, int) or (
            match is not None and steps != int(match.group(1))):
        raise bad(f"its header's env_steps ({steps!r}) does not match its file name")
    missing, extra = sorted(set(template) - set(arrays)), sorted(set(arrays) - set(template))
    if missing or extra:
        raise bad(f"{len(missing)} array(s) missing (e.g. {missing[:2]}), {len(extra)} "
                  f"unexpected (e.g. {extra[:2]}): written by another config or trainer")
    for key, want in template.items():
        got = arrays[key]
        if got.dtype != want.dtype or (got.shape != want.shape
                                       and not key.startswith(ENV_PREFIX + "/")):
            raise bad(f"array {key} is {got.dtype}{list(got.shape)}, the trainer's is "
                      f"{want.dtype}{list(want.shape)}")
    return arrays, meta


def checkpoint_path(directory: Path, env_steps: int) -> Path:
    return directory / f"ckpt_{env_steps:010d}.npz"


def checkpoint_env_steps(path: Path) -> int:
    """The env step a checkpoint was written at, from its name (``ckpt_<env_steps>.npz``)."""
    match = _NAME.search(path.name)
    if match is None:
        raise ValueError(f"{path.name} is not a checkpoint name (ckpt_<10 digits>.npz)")
    return int(match.group(1))


def list_checkpoints(directory: Path) -> list[Path]:
    """Complete checkpoints in ``directory``, oldest first."""
    if not directory.is_dir():
        return []
    return sorted(p for p in directory.iterdir() if _NAME.search(p.name))


def prune_checkpoints(directory: Path, keep: int) -> None:
    for old in list_checkpoints(directory)[:-keep]:
        old.unlink()


# ---- key layout ---------------------------------------------------------------------------
def leaf_key(prefix: str, i: int) -> str:
    """``prefix/0007``: the key of leaf ``i`` (zero-padded, so keys sort in leaf order)."""
    return f"{prefix}/{i:04d}"


def leaves_to_arrays(leaves: list[np.ndarray], prefix: str = AGENT_PREFIX
                     ) -> dict[str, np.ndarray]:
    """``{prefix/0000: leaves[0], ...}`` (default prefix ``agent``)."""
    return {leaf_key(prefix, i): np.asarray(x) for i, x in enumerate(leaves)}


def arrays_to_leaves(arrays: dict[str, np.ndarray], prefix: str = AGENT_PREFIX
                     ) -> list[np.ndarray]:
    """The leaves :func:`leaves_to_arrays` wrote under ``prefix``, in order."""
    head = prefix + "/"
    return [arrays[k] for k in sorted(k for k in arrays if k.startswith(head))]


def prefixed(prefix: str, state: dict[str, Any]) -> dict[str, np.ndarray]:
    """``{prefix/name: array}`` of a named state dict (e.g. a replay buffer's)."""
    return {f"{prefix}/{k}": np.asarray(v) for k, v in state.items()}


def unprefixed(arrays: dict[str, np.ndarray], prefix: str) -> dict[str, np.ndarray]:
    """The state dict :func:`prefixed` wrote under ``prefix``."""
    head = prefix + "/"
    return {k[len(head):]: v for k, v in arrays.items() if k.startswith(head)}
