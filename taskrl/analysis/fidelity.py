"""Relabeling fidelity (thesis 001 §3.6, "Analysis of Relabeling Fidelity", Fig 3.7).

"We train a multi-task policy to convergence on the PointReacher environment. We roll out our
policy on 1000 randomly sampled tasks z, and apply each relabeling method to select from
K = 100 randomly sampled tasks v. For approximate IRL, we compare against N = 10 prior
trajectories. The x-axis shows the weight on energy for the task z used for the rollout, while
the y-axis shows the weight on energy for the task z'." (Fig 3.7 caption.)

:func:`relabel_fidelity` does exactly that for any relabelable family and any policy:

- roll out the policy (deterministic by default: "optimal trajectories") on ``n_cache +
  n_tasks`` tasks z ~ T; the first ``n_cache`` only fill AIR's cache, and each measured
  trajectory is compared against the ``n_cache`` trajectories rolled out just before it;
- for each measured trajectory draw K fresh candidates, all random (the trajectory's own z is
  not among them, unlike in training: :attr:`RelabelContext.own_candidate`), the same K for
  every strategy (one RNG per trajectory), and let each strategy pick one;
- compare the chosen z' with the generating z on each **reward term weight** — the family's
  ``reward_weights(z)`` for linear families (HalfCheetahMultiObjective: the 4 weights), the
  weight vector of ``weights(z)`` for families that have one (PointReacher: goal, energy,
  safety), else the raw coordinates of z — by Pearson correlation and mean absolute error,
  besides the same for every coordinate of z.

The row ``nearest candidate`` is the candidate closest to z in term-weight space: the best any
strategy could do with these K candidates (its correlation is the ceiling at this K).

:func:`write_fidelity` runs it on a trained hindsight run (its policy, and V(s, z) =
min(Q1, Q2)(s, π(s, z), z) for advantage and AIR's tie-break, thesis 001 Eq. 3.8) and writes
``fidelity.json``, ``fidelity.md`` and ``fidelity.png`` (one scatter per strategy and term,
generating vs chosen weight, with y = x) to ``out`` — never into the run directory.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from taskrl.analysis.output import AnalysisOutput, check_outputs, results_dir, write_json_md
from taskrl.data.trajectory import Trajectory, TrajectoryCache
from taskrl.errors import TaskRLError
from taskrl.relabel.base import RelabelContext, ValueFn, candidate_tasks

DEFAULT_STRATEGIES = ("air", "advantage", "max_reward", "random")
"""Fig 3.7's three (approximate IRL, advantage, reward relabeling) plus random as a floor."""
DEFAULT_SEED = 30_000_000
"""First reset seed of the fidelity rollouts (distinct from training and evaluation seeds)."""
NEAREST = "nearest candidate"

PolicyFn = Callable[[np.ndarray, np.ndarray], np.ndarray]
"""``policy(obs (B, obs_dim), tasks (B, task_dim)) -> actions (B, act_dim)``."""


# ---- what "the task" is, per family ---------------------------------------------------------
def reward_terms(family: Any) -> tuple[list[str], Callable[[np.ndarray], np.ndarray]]:
    """Names and ``fn(tasks (n, d)) -> (n, F)`` of the reward-term weights of ``family``:
    ``reward_weights`` (linear families), else ``weights`` (a tuple of per-term weights, as
    PointReacher's), else z itself. Names: the family's ``FEATURES`` / ``reward_term_names``
    when it has F of them, else ``w0 …`` (``z0 …`` for raw coordinates)."""
    fn: Callable[[np.ndarray], np.ndarray]
    rw = getattr(family, "reward_weights", None)
    tw = getattr(family, "weights", None)
    if callable(rw) and callable(getattr(family, "reward_features", None)):
        def fn(z: np.ndarray) -> np.ndarray:
            return np.asarray(rw(np.asarray(z, np.float64), xp=np), np.float64)
        prefix = "w"
    elif callable(tw):
        def fn(z: np.ndarray) -> np.ndarray:
            return np.stack(tw(np.asarray(z, np.float64), xp=np), axis=-1).astype(np.float64)
        prefix = "w"
    else:
        def fn(z: np.ndarray) -> np.ndarray:
            return np.asarray(z, np.float64)
        prefix = "z"
    probe = fn(family.sample_tasks(np.random.default_rng(0), 2))
    n_terms = probe.shape[-1]
    for attr in ("reward_term_names", "FEATURES"):
        names = getattr(family, attr, None)
        if names is not None and len(names) == n_terms and prefix == "w":
            return [str(n) for n in names], fn
    return [f"{prefix}{i}" for i in range(n_terms)], fn


# ---- rollouts --------------------------------------------------------------------------------
def rollout_tasks(make_env: Callable[[], Any], policy: PolicyFn, tasks: np.ndarray,
                  seed: int = DEFAULT_SEED, n_envs: int = 64) -> list[Trajectory]:
    """One episode per task, in lockstep waves of ``n_envs`` envs, env ``i`` of episode ``j``
    reset with seed ``seed + j``. Returns the trajectories in task order."""
    from taskrl.rollout.episodes import run_episodes

    tasks = np.asarray(tasks, np.float32)
    envs = [make_env() for _ in range(min(n_envs, len(tasks)))]
    out: list[Trajectory] = []
    try:
        for start in range(0, len(tasks), len(envs)):
            wave = tasks[start:start + len(envs)]
            ep = run_episodes(envs[:len(wave)], lambda obs, first, w=wave: policy(obs, w),
                              seeds=[seed + start + i for i in range(len(wave))],
                              options=[{"task": z} for z in wave], keep_transitions=True)
            assert ep.transitions is not None
            for z, t in zip(wave, ep.transitions, strict=True):
                out.append(Trajectory(
                    obs=t["obs"].astype(np.float32), actions=t["actions"].astype(np.float32),
                    next_obs=t["next_obs"].astype(np.float32),
                    terminated=t["terminated"].astype(bool), z=z,
                    rewards=t["rewards"].astype(np.float32)))
    finally:
        for env in envs:
            env.close()
    return out


# ---- the measure -----------------------------------------------------------------------------
def _corr(x: np.ndarray, y: np.ndarray) -> float | None:
    """Pearson correlation; None when either side is constant (undefined)."""
    if len(x) < 2 or np.std(x) < 1e-12 or np.std(y) < 1e-12:
        return None
    return float(np.corrcoef(x, y)[0, 1])


def _scores(gen: np.ndarray, chosen: np.ndarray, names: Sequence[str]) -> dict[str, Any]:
    return {name: {"corr": _corr(gen[:, i], chosen[:, i]),
                   "mae": float(np.mean(np.abs(gen[:, i] - chosen[:, i]))),
                   "chosen_mean": float(chosen[:, i].mean()),
                   "chosen_std": float(chosen[:, i].std())}
            for i, name in enumerate(names)}


def candidate_rng(seed: int, j: int) -> np.random.Generator:
    """The RNG of measured trajectory ``j``'s K candidates (every strategy gets a fresh copy).
    The trailing 1 keeps it apart from ``default_rng(seed)``, which draws the tasks: numpy's
    SeedSequence ignores trailing zeros, so ``[seed, 0]`` would repeat the task stream."""
    return np.random.default_rng([seed, j, 1])


def check_arguments(strategies: Sequence[str], k: int, n_cache: int) -> None:
    """One-line errors for strategies that do not pick one task per trajectory, K < 1, N < 0."""
    from taskrl.relabel import RELABELERS

    if not strategies:
        raise TaskRLError("give at least one strategy (e.g. --strategies air,advantage)")
    bad = [s for s in strategies if s not in RELABELERS or s in ("none", "her")]
    if bad:
        raise TaskRLError(f"fidelity strategies must choose one task per trajectory: "
                          f"{', '.join(bad)} cannot; use some of air, advantage, max_reward, random")
    if k < 1 or n_cache < 0:
        raise TaskRLError(f"fidelity needs K >= 1 candidates and N >= 0 cached trajectories, "
                          f"got K={k}, N={n_cache}")


def choose_tasks(
    family: Any, trajectories: Sequence[Trajectory], gamma: float, strategies: Sequence[str],
    value_fn: ValueFn | None, k: int, n_cache: int, seed: int,
    nearest: Callable[[np.ndarray], np.ndarray] | None = None,
) -> tuple[dict[str, np.ndarray], dict[str, list[dict[str, float]]]]:
    """The task each strategy picks (m = 1) for each trajectory after the first ``n_cache``
    (which only fill AIR's cache; each later one enters it after being relabeled), from the
    same K random candidates for every strategy (:func:`candidate_rng`; the own z is not
    among them). Returns ``{strategy: (n, task_dim)}`` and each strategy's per-trajectory
    diagnostics; with ``nearest`` (a term-weight function, :func:`reward_terms`) also the row
    :data:`NEAREST`, the candidate closest to z in that space."""
    from taskrl.relabel import make_relabeler

    relabelers = {s: make_relabeler(s, k=k, m=1) for s in strategies}
    horizon = max(len(t) for t in trajectories)
    obs_dim, act_dim = trajectories[0].obs.shape[-1], trajectories[0].actions.shape[-1]
    cache = TrajectoryCache(max(n_cache, 1), horizon, obs_dim, act_dim)
    for traj in trajectories[:n_cache]:
        cache.add(traj)
    rows: dict[str, list[np.ndarray]] = {s: [] for s in strategies}
    if nearest is not None:
        rows[NEAREST] = []
    diags: dict[str, list[dict[str, float]]] = {s: [] for s in strategies}
    for j, traj in enumerate(trajectories[n_cache:]):
        def ctx(j: int = j) -> RelabelContext:
            return RelabelContext(family=family, gamma=gamma, rng=candidate_rng(seed, j),
                                  cache=cache if n_cache > 0 else None, value_fn=value_fn,
                                  own_candidate=False)

        for s, relabeler in relabelers.items():
            rows[s].append(np.asarray(relabeler.select([traj], ctx())[0][0], np.float32))
            diags[s].append(relabeler.diagnostics())
        if nearest is not None:
            cands = candidate_tasks(traj, ctx(), k)  # the same K every strategy saw
            dist = np.linalg.norm(nearest(cands) - nearest(traj.z[None]), axis=-1)
            rows[NEAREST].append(cands[int(np.argmin(dist))])
        if n_cache > 0:
            cache.add(traj)
    return {s: np.stack(r) for s, r in rows.items()}, diags


def relabel_fidelity(
    family: Any, trajectories: Sequence[Trajectory], gamma: float,
    strategies: Sequence[str] = DEFAULT_STRATEGIES, value_fn: ValueFn | None = None,
    k: int = 100, n_cache: int = 10, seed: int = DEFAULT_SEED,
) -> dict[str, Any]:
    """Fidelity of each strategy on ``trajectories`` (each with its generating ``z``).

    The first ``n_cache`` trajectories only fill the AIR cache; each later one is relabeled
    by every strategy (m = 1) from the same K random candidates and then enters the cache.
    Returns ``{"terms", "n", "k", "n_cache", "generating": {"z", "terms"}, "strategies":
    {name: {"chosen_z", "chosen_terms", "terms": {term: {corr, mae, chosen_mean, chosen_std}},
    "z": {...per coordinate...}, "diagnostics"}}}`` (arrays as lists), with the row
    :data:`NEAREST` (the candidate nearest to z in term space) last.
    """
    check_arguments(strategies, k, n_cache)
    if len(trajectories) <= n_cache:
        raise TaskRLError(f"{len(trajectories)} trajectories leave none to measure after the "
                          f"{n_cache} that fill the cache; roll out more tasks")
    if value_fn is None and "advantage" in strategies:
        raise TaskRLError("advantage relabeling needs the agent's value function V(s, z)")
    names, term_fn = reward_terms(family)
    chosen, diags = choose_tasks(family, trajectories, gamma, strategies, value_fn, k, n_cache,
                                 seed, nearest=term_fn)
    measured = trajectories[n_cache:]
    gen_z = np.stack([t.z for t in measured]).astype(np.float64)
    gen_terms = term_fn(gen_z)
    zn = [f"z{i}" for i in range(gen_z.shape[1])]
    out_strats = {}
    for s, rows in chosen.items():
        cz = rows.astype(np.float64)
        ct = term_fn(cz)
        entry = {"chosen_z": cz.tolist(), "chosen_terms": ct.tolist(),
                 "terms": _scores(gen_terms, ct, names), "z": _scores(gen_z, cz, zn)}
        if s in diags:
            keys = sorted({key for d in diags[s] for key in d})
            entry["diagnostics"] = {key: float(np.mean([d[key] for d in diags[s] if key in d]))
                                    for key in keys}
        out_strats[s] = entry
    return {"terms": names, "n": len(measured), "k": k, "n_cache": n_cache, "gamma": gamma,
            "seed": seed, "generating": {"z": gen_z.tolist(), "terms": gen_terms.tolist()},
            "strategies": out_strats}


# ---- a trained run ---------------------------------------------------------------------------
def fidelity_of_run(run_dir: Path | str, n_tasks: int = 1000, k: int = 100, n_cache: int = 10,
                    strategies: Sequence[str] = DEFAULT_STRATEGIES, seed: int = DEFAULT_SEED,
                    deterministic: bool = True) -> dict[str, Any]:
    """:func:`relabel_fidelity` on the newest checkpoint of the hindsight run in ``run_dir``
    (opened read-only), with its policy on ``n_cache + n_tasks`` tasks z ~ T (drawn with
    ``seed``) and its V(s, z)."""
    from taskrl.config import GHConfig
    from taskrl.run import Run, load_config
    from taskrl.tasks.registry import make_family

    if n_tasks < 1:
        raise TaskRLError(f"--tasks must be >= 1, got {n_tasks}")
    check_arguments(strategies, k, n_cache)
    config = load_config(Path(run_dir))
    if not isinstance(config, GHConfig):
        raise TaskRLError(f"{run_dir} is a {config.algo} run; `taskrl fidelity` needs a "
                          "Generalized Hindsight run (a gh-* preset)")
    run = Run.open(Path(run_dir))  # read-only: nothing in the run dir changes
    try:
        trainer = run.trainer
        family, agent = trainer.family, trainer.agent
        rng = np.random.default_rng(seed)
        tasks = family.sample_tasks(rng, n_cache + n_tasks)

        def policy(obs: np.ndarray, z: np.ndarray) -> np.ndarray:
            return agent.act(obs, z, rng, deterministic)

        trajs = rollout_tasks(lambda: make_family(config.env), policy, tasks, seed=seed)
        res = relabel_fidelity(family, trajs, config.gamma, strategies, value_fn=agent.value,
                               k=k, n_cache=n_cache, seed=seed)
    finally:
        close = getattr(run.trainer, "close", None)
        if close is not None:
            close()
    res.update({"run_dir": str(run_dir), "env": config.env, "relabeler": config.relabeler,
                "env_steps": int(run.trainer.env_steps), "deterministic": deterministic,
                "checkpoint": str(run.checkpoint)})
    return res


def fidelity_markdown(res: dict[str, Any]) -> str:
    """Correlation (and MAE) of chosen vs generating weight, rows = strategies, columns =
    terms."""
    names = res["terms"]
    source = f"{res['n']} trajectories"
    if "env" in res:
        policy = "deterministic" if res.get("deterministic", True) else "stochastic"
        source += (f" of `{res['env']}` ({policy} policy of a `{res['relabeler']}` run at "
                   f"{res['env_steps']} env steps)")
    lines = [
        "# Relabeling fidelity (thesis 001 Fig 3.7)", "",
        (f"{source}; each strategy picks one of K = {res['k']} random candidates (the own z "
         f"is not among them); AIR compares against the N = {res['n_cache']} trajectories "
         "rolled out before each one. Cell: Pearson correlation of the chosen vs the "
         "generating task's weight on each reward term (mean absolute error in brackets); "
         f"1 = perfect fidelity. `{NEAREST}`: the candidate closest to z in term space, the "
         "ceiling at this K."),
        "",
        "| strategy | " + " | ".join(names) + " |",
        "|---|" + "---:|" * len(names),
    ]
    for s, entry in res["strategies"].items():
        cells = []
        for n in names:
            t = entry["terms"][n]
            corr = "n/a" if t["corr"] is None else f"{t['corr']:.3f}"
            cells.append(f"{corr} ({t['mae']:.3f})")
        lines.append(f"| {s} | " + " | ".join(cells) + " |")
    air = res["strategies"].get("air", {}).get("diagnostics", {})
    if "air_chosen_percentile" in air:
        lines += ["", (f"AIR: mean percentile of the chosen task "
                       f"{air['air_chosen_percentile']:.3f}; mean number of candidates tied at "
                       f"the top {air.get('air_top_ties', 0):.1f}.")]
    return "\n".join(lines) + "\n"


def fidelity_png(res: dict[str, Any], path: Path) -> Path:
    """One scatter per (strategy, term): generating weight (x) vs chosen weight (y), y = x."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names, strats = res["terms"], list(res["strategies"])
    gen = np.asarray(res["generating"]["terms"])
    fig, axes = plt.subplots(len(strats), len(names), squeeze=False,
                             figsize=(2.6 * len(names) + 0.6, 2.4 * len(strats) + 0.4))
    for r, s in enumerate(strats):
        ch = np.asarray(res["strategies"][s]["chosen_terms"])
        for c, n in enumerate(names):
            ax = axes[r][c]
            ax.scatter(gen[:, c], ch[:, c], s=4, alpha=0.5)
            lo = float(min(gen[:, c].min(), ch[:, c].min()))
            hi = float(max(gen[:, c].max(), ch[:, c].max()))
            ax.plot([lo, hi], [lo, hi], color="k", lw=0.8)
            corr = res["strategies"][s]["terms"][n]["corr"]
            ax.set_title(f"{s}: {n}" + ("" if corr is None else f" (r={corr:.2f})"), fontsize=8)
            if r == len(strats) - 1:
                ax.set_xlabel("weight of z (rollout)", fontsize=7)
            if c == 0:
                ax.set_ylabel("weight of z' (chosen)", fontsize=7)
            ax.tick_params(labelsize=6)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def write_fidelity(run_dir: Path | str, out: Path | str, n_tasks: int = 1000, k: int = 100,
                   n_cache: int = 10, strategies: Sequence[str] = DEFAULT_STRATEGIES,
                   seed: int = DEFAULT_SEED, deterministic: bool = True,
                   force: bool = False) -> AnalysisOutput:
    """:func:`fidelity_of_run`, then ``fidelity.{json,md,png}`` in ``out`` (the CLI's default
    is ``taskrl-results/<run>-<hash>``; never the run directory; existing files replaced only
    with ``force``)."""
    out_dir = results_dir(run_dir, out, "taskrl fidelity")
    check_outputs(out_dir, ["fidelity.json", "fidelity.md", "fidelity.png"], force,
                  "taskrl fidelity")
    res = fidelity_of_run(run_dir, n_tasks, k, n_cache, strategies, seed, deterministic)
    md = fidelity_markdown(res)
    json_path, md_path, png = write_json_md(
        out_dir, "fidelity", res, md, lambda: fidelity_png(res, out_dir / "fidelity.png"))
    return AnalysisOutput(json_path, md_path, md, res, png)


__all__ = ["DEFAULT_SEED", "DEFAULT_STRATEGIES", "NEAREST", "candidate_rng",
           "check_arguments", "choose_tasks",
           "fidelity_markdown", "fidelity_of_run", "fidelity_png", "relabel_fidelity",
           "reward_terms", "rollout_tasks", "write_fidelity"]
