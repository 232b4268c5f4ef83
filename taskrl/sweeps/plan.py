"""What a sweep runs and where it keeps it: the grid × seeds plan and the sweep manifest.

Sweep directory layout (``taskrl sweep``, any backend; ``taskrl report`` reads it)::

    SWEEP_DIR/sweep.json        the manifest (below), rewritten atomically as trials change
    SWEEP_DIR/<trial>/          one ordinary run directory per trial (taskrl/run.py layout)
    SWEEP_DIR/<trial>.log       its stdout + stderr (every attempt, retries marked)

``<trial>`` is ``seed<N>`` without a grid, and ``<key>=<value>_..._seed<N>`` with one (values
made file-name safe; the manifest keeps them exactly). The manifest, format 1::

    {"taskrl_sweep": 1, "preset": str, "overrides": [key=value, ...], "grid": {key: [raw, ...]},
     "seeds": [int, ...], "backend": str, "vectorize": bool, "created": iso, "updated": iso,
     "trials": [{"name", "run_dir" (relative), "log" (relative or null), "seed",
                 "params": {key: raw} (this trial's grid point), "overrides": [all key=value],
                 "state": pending|running|done|failed, "attempts", "node", "env_steps",
                 "eval_return", "error"}, ...]}

``taskrl sweep --resume SWEEP_DIR`` reads it: ``done`` trials are left alone, the others resume
their run directory (or start it, if it was never created).
"""

from __future__ import annotations

import itertools
import json
import re
import shutil
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from taskrl.atomic import write_atomic
from taskrl.errors import TaskRLError
from taskrl.sweeps.base import Trial, TrialResult

MANIFEST = "sweep.json"
FORMAT = 1


def split_values(raw: str) -> list[str]:
    """``v1,v2,...`` split at the commas outside brackets; a bracketed value (``[16,16]`` or
    ``(16,16)``, for tuple fields such as ``hidden``) loses its brackets."""
    values, depth, cur = [], 0, ""
    for ch in raw:
        if ch in "([":
            depth += 1
        elif ch in ")]":
            depth -= 1
        if ch == "," and depth == 0:
            values.append(cur)
            cur = ""
        else:
            cur += ch
    values.append(cur)
    out = []
    for v in (v.strip() for v in values):
        if len(v) >= 2 and v[0] in "([" and v[-1] in ")]":
            v = v[1:-1]
        out.append(v)
    return out


def parse_grid(items: Sequence[str]) -> dict[str, list[str]]:
    """``--grid key=v1,v2 ...`` -> {key: [raw values]} (checked against a config by
    :func:`plan_sweep`)."""
    grid: dict[str, list[str]] = {}
    for item in items:
        key, sep, raw = item.partition("=")
        key = key.strip()
        values = split_values(raw) if sep else []
        if not key or not sep or not raw.strip() or any(not v for v in values):
            raise TaskRLError(f"--grid {item!r} is not key=v1,v2,... (bracket tuple values: "
                              "hidden=[64,64],[128,128])")
        if key == "seed":
            raise TaskRLError("--grid seed=... is what --seeds / --first-seed are for")
        if key in grid:
            raise TaskRLError(f"--grid names {key!r} twice; give all its values in one list")
        if len(set(values)) < len(values):
            raise TaskRLError(f"--grid {item!r} repeats a value")
        grid[key] = values
    return grid


def _safe(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9._=+-]+", "-", text).strip("-") or "x"


def trial_name(params: dict[str, str], seed: int) -> str:
    """``seed<N>``, or ``<key>=<value>_..._seed<N>`` for a grid point."""
    parts = [f"{_safe(k)}={_safe(v)}" for k, v in params.items()]
    return "_".join([*parts, f"seed{seed}"])


@dataclass
class PlannedTrial:
    name: str
    seed: int
    params: dict[str, str]
    overrides: list[str]
    state: str = "pending"
    attempts: int = 0
    node: str | None = None
    env_steps: int | None = None
    eval_return: float | None = None
    error: str | None = None
    run_dir: str | None = None
    """Relative to the sweep dir (None: ``name``; ``--vectorize`` records where it went)."""

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "run_dir": self.run_dir or self.name, "log": f"{self.name}.log",
                "seed": self.seed, "params": self.params, "overrides": self.overrides,
                "state": self.state, "attempts": self.attempts, "node": self.node,
                "env_steps": self.env_steps, "eval_return": self.eval_return,
                "error": self.error}


@dataclass
class SweepPlan:
    """A sweep's trials (grid points × seeds, grid-major) and the manifest that records them."""

    root: Path
    preset: str
    overrides: list[str]
    grid: dict[str, list[str]]
    seeds: list[int]
    backend: str = "local"
    vectorize: bool = False
    trials: list[PlannedTrial] = field(default_factory=list)
    created: str = ""

    @property
    def manifest_path(self) -> Path:
        return self.root / MANIFEST

    def points(self) -> list[dict[str, str]]:
        keys = list(self.grid)
        return [dict(zip(keys, combo, strict=True))
                for combo in itertools.product(*(self.grid[k] for k in keys))]

    def trial(self, t: PlannedTrial, resume: bool) -> Trial:
        """The backend trial for ``t``: a new run, or ``taskrl resume`` of its run dir."""
        run_dir = self.root / (t.run_dir or t.name)
        if resume:
            return Trial(run_dir=run_dir, resume=True, log=self.root / f"{t.name}.log",
                         name=t.name)
        return Trial(run_dir=run_dir, preset=self.preset, overrides=tuple(t.overrides),
                     log=self.root / f"{t.name}.log", name=t.name)

    def to_dict(self) -> dict[str, Any]:
        return {"taskrl_sweep": FORMAT, "preset": self.preset, "overrides": self.overrides,
                "grid": self.grid, "seeds": self.seeds, "backend": self.backend,
                "vectorize": self.vectorize, "created": self.created,
                "updated": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
                "trials": [t.to_dict() for t in self.trials]}

    def write(self) -> None:
        """Rewrite the manifest atomically (a killed driver leaves the old or the new one)."""
        write_atomic(self.manifest_path, json.dumps(self.to_dict(), indent=1) + "\n")

    def record(self, r: TrialResult) -> None:
        """Copy a backend result's state into the manifest's trial of the same name."""
        for t in self.trials:
            if t.name == r.trial.name:
                t.state, t.attempts, t.node = r.state.value, r.attempts, r.node
                t.env_steps, t.eval_return, t.error = r.env_steps, r.eval_return, r.error
                return


def plan_sweep(root: Path, preset: str, overrides: Sequence[str], grid: dict[str, list[str]],
               seeds: Sequence[int], backend: str = "local",
               vectorize: bool = False) -> SweepPlan:
    """Check every grid point against the preset's config (a bad key or value is a one-line
    error naming the grid) and lay out the trials."""
    from taskrl.config import apply_overrides
    from taskrl.presets import get_preset

    base_keys = {o.partition("=")[0] for o in overrides}
    clash = sorted(base_keys & set(grid))
    if clash:
        raise TaskRLError(f"{', '.join(clash)} given both as key=value and in --grid; keep one")
    if "seed" in base_keys:
        raise TaskRLError("seed=... is what --seeds / --first-seed are for")
    if not seeds:
        raise TaskRLError("--seeds must be at least 1")
    config = get_preset(preset)
    apply_overrides(config, list(overrides))  # the fixed part first: its own message
    plan = SweepPlan(root=Path(root), preset=preset, overrides=list(overrides), grid=grid,
                     seeds=list(seeds), backend=backend, vectorize=vectorize,
                     created=time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()))
    for point in plan.points():
        point_args = [f"{k}={v}" for k, v in point.items()]
        try:
            apply_overrides(config, [*overrides, *point_args])
        except TaskRLError as exc:
            raise TaskRLError(f"--grid point {' '.join(point_args)}: {exc}") from None
        for s in seeds:
            plan.trials.append(PlannedTrial(
                name=trial_name(point, s) if point else f"seed{s}", seed=int(s),
                params=dict(point), overrides=[f"seed={s}", *overrides, *point_args]))
    return plan


def load_plan(root: Path) -> SweepPlan:
    """The plan of an existing sweep dir (``--resume``); a missing or damaged manifest is a
    one-line error."""
    path = Path(root) / MANIFEST
    if not path.is_file():
        raise TaskRLError(f"{root} is not a sweep dir (no {MANIFEST}); start it with "
                          "`taskrl sweep PRESET ...`")
    try:
        raw = json.loads(path.read_text())
        if raw.get("taskrl_sweep") != FORMAT:
            raise ValueError(f"format {raw.get('taskrl_sweep')!r}, expected {FORMAT}")
        plan = SweepPlan(root=Path(root), preset=raw["preset"], overrides=list(raw["overrides"]),
                         grid={k: list(v) for k, v in raw["grid"].items()},
                         seeds=[int(s) for s in raw["seeds"]], backend=raw["backend"],
                         vectorize=bool(raw["vectorize"]), created=raw["created"])
        for t in raw["trials"]:
            plan.trials.append(PlannedTrial(
                name=t["name"], seed=int(t["seed"]), params=dict(t["params"]),
                overrides=list(t["overrides"]), state=t["state"],
                attempts=int(t.get("attempts") or 0), node=t.get("node"),
                env_steps=t.get("env_steps"), eval_return=t.get("eval_return"),
                error=t.get("error"),
                run_dir=t.get("run_dir") if t.get("run_dir") != t["name"] else None))
    except (ValueError, KeyError, TypeError, AttributeError) as exc:
        raise TaskRLError(f"{path} is damaged ({type(exc).__name__}: {exc}); restore it") from None
    return plan


def resumable_trials(plan: SweepPlan) -> tuple[list[Trial], list[str]]:
    """``--resume``: a trial for every manifest trial not ``done`` — ``taskrl resume`` where
    its run dir has a config, a fresh run otherwise (a partial dir without one is cleared) —
    and the names of the done ones, which are not run again."""
    trials, done = [], []
    for t in plan.trials:
        if t.state == "done":
            done.append(t.name)
            continue
        run_dir = plan.root / (t.run_dir or t.name)
        started = (run_dir / "config.yaml").is_file()
        if run_dir.exists() and not started:
            shutil.rmtree(run_dir)
        t.state = "pending"
        trials.append(plan.trial(t, resume=started))
    return trials, done
