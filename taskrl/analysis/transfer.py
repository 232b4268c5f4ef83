"""Zero-shot transfer to dynamics perturbations (thesis 001 §2.6, Table 2.1).

"The final return in the initial environment is shown, as well as the average return over 25
rollouts in each new modified environment" (Table 2.1 caption). For each run we restore the
newest checkpoint, build fresh envs exactly like the run's eval env (``make_env(config.env)``,
then the trainer's ``env_wrapper``, e.g. PPO's action repeat), apply one
:class:`~taskrl.tasks.perturb.Perturbation` at a time and call the trainer's
``evaluate_on(env, episodes, seed)`` (deterministic policy). Every env is reset with the same
seeds ``seed, seed + 1, …``, so the rows differ only in the dynamics.

Rows: ``initial`` (unperturbed) first, then one per perturbation, each with the mean and std of
the episode returns and the change vs ``initial`` in percent, ``100 (R - R_initial) /
|R_initial|`` (``None`` when ``R_initial`` is 0). :func:`write_transfer` evaluates several runs
and lays them out as Table 2.1 does: rows = perturbations, one (return, % change) column pair
per run, e.g. flat PPO and HiPPO side by side.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from taskrl.errors import TaskRLError
from taskrl.outputs import refuse_overwrite
from taskrl.tasks.perturb import (
    Perturbation,
    apply_perturbation,
    default_perturbations,
    parse_perturbations,
)

#: first reset seed of the transfer rollouts (distinct from the training-time eval seed 10⁷)
DEFAULT_SEED = 20_000_000
INITIAL = "initial"


def _as_perturbations(
    perturbations: Iterable[Perturbation | str] | None, env_name: str
) -> list[Perturbation]:
    if perturbations is None:
        return default_perturbations(env_name)
    out: list[Perturbation] = []
    for p in perturbations:
        out.extend([p] if isinstance(p, Perturbation) else parse_perturbations(p))
    return out


def _check_episodes(episodes: int) -> None:
    if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 1:
        raise TaskRLError(f"episodes must be a positive integer (e.g. --episodes 25), got "
                          f"{episodes!r}")


def load_trained_run(run_dir: Path | str) -> Any:
    """``Run.open`` (read-only) on a run dir that must hold a checkpoint (a ``TaskRLError``
    otherwise)."""
    from taskrl.checkpoint import list_checkpoints
    from taskrl.run import Run, load_config

    run_dir = Path(run_dir)
    load_config(run_dir)  # "not a run directory" before anything is built
    if not list_checkpoints(run_dir / "checkpoints"):
        raise TaskRLError(
            f"{run_dir} has no checkpoint to evaluate; train it first (`taskrl train PRESET "
            f"--run-dir {run_dir}`) or pass a run dir with checkpoints/"
        )
    run = Run.open(run_dir)  # read-only: the run dir is never changed
    if not callable(getattr(run.trainer, "evaluate_on", None)):
        raise TaskRLError(
            f"{run_dir}: the {run.config.algo} trainer ({type(run.trainer).__name__}) has no "
            "evaluate_on(env, episodes, seed), which transfer needs; use a PPO or HiPPO run"
        )
    return run


def _row(label: str, p: Perturbation | None, returns: Sequence[float], changed: int,
         initial: float | None) -> dict[str, Any]:
    r = np.asarray(returns, dtype=np.float64)
    mean = float(r.mean())
    change = None if initial is None or initial == 0 else 100.0 * (mean - initial) / abs(initial)
    return {"perturbation": label, "kind": None if p is None else p.kind,
            "factor": 1.0 if p is None else p.factor, "return_mean": mean,
            "return_std": float(r.std()), "change_pct": 0.0 if p is None else change,
            "changed_entries": changed, "returns": r.tolist()}


def transfer_table(
    run_dir: Path | str | Any,
    perturbations: Iterable[Perturbation | str] | None = None,
    episodes: int = 25,
    seed: int = DEFAULT_SEED,
) -> list[dict[str, Any]]:
    """Returns on the initial env and on each perturbed env (thesis 001 Table 2.1).

    ``run_dir``: a run directory (its newest checkpoint is restored) or an already loaded
    :class:`taskrl.run.Run`. ``perturbations``: :class:`Perturbation` s or ``"kind=factor"``
    strings; ``None`` = :func:`~taskrl.tasks.perturb.default_perturbations` for the run's env.
    Returns one dict per row, ``initial`` first: ``perturbation`` (label), ``kind``,
    ``factor``, ``return_mean``, ``return_std``, ``change_pct`` (vs initial, ``None`` if the
    initial return is 0), ``changed_entries`` (model entries the perturbation changed) and the
    per-episode ``returns`` (``episodes`` of them).
    """
    from taskrl.tasks.registry import make_env

    _check_episodes(episodes)
    run = run_dir if hasattr(run_dir, "trainer") else load_trained_run(run_dir)
    env_name = getattr(run.config, "env", None)
    if not isinstance(env_name, str):
        raise TaskRLError(f"{run.run_dir}: config has no env name; transfer needs one")
    perts = _as_perturbations(perturbations, env_name)
    trainer = run.trainer
    wrap = getattr(trainer, "env_wrapper", None) or (lambda e: e)

    def evaluate(p: Perturbation | None) -> tuple[list[float], int]:
        env = make_env(env_name)
        try:
            changed = 0 if p is None else apply_perturbation(env, p)
            return list(trainer.evaluate_on(wrap(env), episodes, seed)), changed
        finally:
            env.close()

    base_returns, _ = evaluate(None)
    rows = [_row(INITIAL, None, base_returns, 0, None)]
    initial = rows[0]["return_mean"]
    for p in perts:
        returns, changed = evaluate(p)
        rows.append(_row(p.label, p, returns, changed, initial))
    return rows


# ----- the table ----------------------------------------------------------------------------
def _names(run_dirs: Sequence[Path]) -> list[str]:
    """Column names: the run dir names, with the parent added where two would clash."""
    names = [p.name or str(p) for p in run_dirs]
    if len(set(names)) < len(names):
        names = [f"{p.parent.name}/{p.name}" if p.parent.name else p.name for p in run_dirs]
    if len(set(names)) < len(names):
        names = [str(p) for p in run_dirs]
    return names


def _fmt_change(change: float | None) -> str:
    return "n/a" if change is None or not math.isfinite(change) else f"{change:+.1f}%"


def transfer_markdown(results: Sequence[dict[str, Any]], episodes: int, seed: int) -> str:
    """Table 2.1 layout: rows = perturbations (``initial`` first), columns = (return, % change)
    per run. ``results``: ``{"name", "env", "rows"}`` per run."""
    labels: list[str] = []
    for res in results:
        labels += [r["perturbation"] for r in res["rows"] if r["perturbation"] not in labels]
    header = ["perturbation"]
    for res in results:
        header += [f"{res['name']} return", f"{res['name']} Δ vs initial"]
    lines = [
        "# Zero-shot transfer to dynamics perturbations (thesis 001 Table 2.1)",
        "",
        (f"Mean ± std return of the deterministic policy over {episodes} rollouts per env "
         f"(reset seeds {seed}…{seed + episodes - 1}, the same in every env); Δ = change of "
         "the mean vs the initial env."),
        "",
        "| " + " | ".join(header) + " |",
        "|" + "|".join(["---"] + ["---:"] * (len(header) - 1)) + "|",
    ]
    for label in labels:
        cells = [label]
        for res in results:
            row = next((r for r in res["rows"] if r["perturbation"] == label), None)
            if row is None:
                cells += ["–", "–"]
            else:
                cells += [f"{row['return_mean']:.3f} ± {row['return_std']:.3f}",
                          "—" if row["kind"] is None else _fmt_change(row["change_pct"])]
        lines.append("| " + " | ".join(cells) + " |")
    lines.append("")
    lines += [f"- {res['name']}: env `{res['env']}`, {res['env_steps']} env steps "
              f"({res['run_dir']})" for res in results]
    noops = [f"{r['perturbation']} ({res['name']})" for res in results for r in res["rows"]
             if r["kind"] is not None and r["changed_entries"] == 0]
    if noops:
        lines.append(f"- no-op (every affected model value is 0): {', '.join(noops)}")
    return "\n".join(lines) + "\n"


@dataclass
class TransferOutput:
    json_path: Path
    md_path: Path
    markdown: str
    results: list[dict[str, Any]]


def write_transfer(
    run_dirs: Sequence[Path | str],
    perturbations: Iterable[Perturbation | str] | None = None,
    episodes: int = 25,
    seed: int = DEFAULT_SEED,
    out: Path | str | None = None,
    force: bool = False,
) -> TransferOutput:
    """:func:`transfer_table` for each run, then ``transfer.json`` and ``transfer.md`` in
    ``out`` (default: the first run's ``eval/``). All runs are checked before any is
    evaluated, so a bad run dir fails fast; so is an existing output without ``force``."""
    if not run_dirs:
        raise TaskRLError("give at least one run dir")
    _check_episodes(episodes)
    dirs = [Path(p) for p in run_dirs]
    perts = None if perturbations is None else list(perturbations)
    if perts is not None:
        _as_perturbations(perts, "")  # validate strings before the (slow) evaluations
    out_dir = Path(out) if out is not None else dirs[0] / "eval"
    json_path, md_path = out_dir / "transfer.json", out_dir / "transfer.md"
    refuse_overwrite([json_path, md_path], force, "taskrl transfer")
    runs = [load_trained_run(d) for d in dirs]
    results = []
    for name, d, run in zip(_names(dirs), dirs, runs, strict=True):
        rows = transfer_table(run, perts, episodes=episodes, seed=seed)
        results.append({"name": name, "run_dir": str(d), "algo": run.config.algo,
                        "env": run.config.env, "env_steps": int(run.trainer.env_steps),
                        "rows": rows})
    out_dir.mkdir(parents=True, exist_ok=True)
    md = transfer_markdown(results, episodes, seed)
    json_path.write_text(json.dumps({"episodes": episodes, "seed": seed, "runs": results},
                                    indent=2))
    md_path.write_text(md)
    return TransferOutput(json_path, md_path, md, results)


__all__ = ["DEFAULT_SEED", "INITIAL", "TransferOutput", "load_trained_run", "transfer_markdown",
           "transfer_table", "write_transfer"]
