"""The critic's error on the tasks a relabeler chooses (why advantage relabeling can degrade).

Advantage relabeling (thesis 001 Algorithm 5, Eq. 3.7-3.8) keeps z' = argmax_k R(τ|v_k) −
V̂(s_0, v_k) over K candidates. With an estimated V̂ = V + ε the argmax favours candidates
whose error ε is most negative, so the chosen task's value is underestimated and its advantage
overestimated by E[−ε | chosen] > 0: the winner's curse of selecting on a noisy estimate,
larger for larger K and a noisier critic. A random candidate carries no such bias. This
module measures it on a trained hindsight run:

- roll out the run's policy (stochastic, as in training) on ``n_tasks`` tasks z ~ T, episode
  ``j`` reset with seed ``seed + j``;
- each strategy picks one of the same K random candidates per trajectory
  (:func:`taskrl.analysis.fidelity.choose_tasks`; the own z is not among them);
- for each chosen task and each trajectory's own z: V̂(s_0, z) from the agent, and a
  Monte-Carlo estimate V_MC(s_0, z) from ``n_rollouts`` episodes reset with the same seed (so
  from the same s_0), whose first action is π_det(s_0, z) as in V̂'s definition (Eq. 3.8)
  and whose later actions come from the stochastic policy; discounted returns under z.

Per strategy: mean V̂, V_MC and their difference ``bias = V̂ − V_MC`` (with its standard
error over trajectories), the estimated advantage R(τ|z) − V̂ and the Monte-Carlo one
R(τ|z) − V_MC. SAC's soft Q also holds the entropy bonus −α Σ_{t≥1} γ^t log π(a_t|s_t):
V_MC adds it when the agent gives it (:meth:`taskrl.agents.sac.SACAgent.entropy_bonus`), so
an accurate critic has bias ≈ 0 on every row. Compare the rows' biases with each other
(``random``: the critic's error on a task drawn without selection; ``own``: on the task the
trajectory was collected for).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from taskrl.analysis.fidelity import DEFAULT_SEED, check_arguments, choose_tasks, rollout_tasks
from taskrl.analysis.output import AnalysisOutput, check_outputs, results_dir, write_json_md
from taskrl.data.trajectory import Trajectory
from taskrl.errors import TaskRLError
from taskrl.relabel.base import ValueFn

OWN = "own"
"""The row of each trajectory's own z (the task it was collected for)."""
DEFAULT_STRATEGIES = ("advantage", "random")

ActFn = Callable[[np.ndarray, np.ndarray, bool], np.ndarray]
"""``act(obs (B, obs_dim), tasks (B, task_dim), deterministic) -> actions (B, act_dim)``."""
BonusFn = Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]
"""``bonus(obs (B, obs_dim), tasks (B, task_dim), actions (B, act_dim)) -> (B,)``: the
per-step term a soft critic adds to the reward (SAC: −α log π(a|s, z),
:meth:`taskrl.agents.sac.SACAgent.entropy_bonus`)."""


def mc_values(make_env: Callable[[], Any], act: ActFn, tasks: np.ndarray, seeds: Sequence[int],
              gamma: float, n_rollouts: int, n_envs: int = 64, bonus: BonusFn | None = None
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Monte-Carlo V(s_0, z) for each ``tasks[i]``: the mean discounted return of
    ``n_rollouts`` episodes reset with ``seeds[i]``, first action ``act(.., True)`` (π_det),
    then ``act(.., False)``; with ``bonus``, ``γ^t bonus(s_t, z, a_t)`` is added at every step
    t ≥ 1 (the soft value of a soft critic's Q(s_0, π_det(s_0))). Returns the values ``(n,)``,
    the standard error of each ``(n,)`` and the first observation of every rollout
    ``(n, n_rollouts, obs_dim)``."""
    from taskrl.rollout.episodes import run_episodes

    tasks = np.asarray(tasks, np.float32)
    n = len(tasks)
    rep_tasks = np.repeat(tasks, n_rollouts, axis=0)
    rep_seeds = np.repeat(np.asarray(seeds, np.int64), n_rollouts)
    envs = [make_env() for _ in range(min(n_envs, len(rep_tasks)))]
    returns = np.zeros(len(rep_tasks))
    first_obs: list[np.ndarray] = []
    try:
        for start in range(0, len(rep_tasks), len(envs)):
            wave = rep_tasks[start:start + len(envs)]

            def policy(obs: np.ndarray, first: np.ndarray, w: np.ndarray = wave) -> np.ndarray:
                a = np.array(act(obs, w, False), np.float32)
                if first.any():
                    a[first] = act(obs[first], w[first], True)
                return a

            ep = run_episodes(envs[:len(wave)], policy,
                              seeds=[int(s) for s in rep_seeds[start:start + len(wave)]],
                              options=[{"task": z} for z in wave], keep_transitions=True)
            assert ep.transitions is not None
            rewards = [np.array(t["rewards"], np.float64) for t in ep.transitions]
            if bonus is not None:  # one call for the whole wave's steps t >= 1
                later = [t["obs"][1:] for t in ep.transitions]
                z = np.repeat(wave, [len(o) for o in later], axis=0)
                extra = np.asarray(bonus(np.concatenate(later).astype(np.float32), z,
                                         np.concatenate([t["actions"][1:] for t in
                                                         ep.transitions]).astype(np.float32)),
                                   np.float64)
                cuts = np.cumsum([len(o) for o in later])[:-1]
                for r, e in zip(rewards, np.split(extra, cuts), strict=True):
                    r[1:] += e
            for i, (t, r) in enumerate(zip(ep.transitions, rewards, strict=True)):
                first_obs.append(np.asarray(t["obs"][0], np.float32))
                returns[start + i] = float(np.sum(r * gamma ** np.arange(len(r))))
    finally:
        for env in envs:
            env.close()
    per_task = returns.reshape(n, n_rollouts)
    se = per_task.std(axis=1, ddof=1) / np.sqrt(n_rollouts) if n_rollouts > 1 else \
        np.zeros(n)
    return per_task.mean(axis=1), se, np.stack(first_obs).reshape(n, n_rollouts, -1)


def _summary(v_hat: np.ndarray, v_mc: np.ndarray, ret: np.ndarray) -> dict[str, float]:
    bias = v_hat - v_mc
    n = len(bias)
    return {"value_hat_mean": float(v_hat.mean()), "value_mc_mean": float(v_mc.mean()),
            "bias_mean": float(bias.mean()),
            "bias_se": float(bias.std(ddof=1) / np.sqrt(n)) if n > 1 else 0.0,
            "advantage_hat_mean": float((ret - v_hat).mean()),
            "advantage_mc_mean": float((ret - v_mc).mean()),
            "return_mean": float(ret.mean())}


def value_error(
    family: Any, trajectories: Sequence[Trajectory], reset_seeds: Sequence[int], gamma: float,
    value_fn: ValueFn, act: ActFn, make_env: Callable[[], Any],
    strategies: Sequence[str] = DEFAULT_STRATEGIES, k: int = 100, n_rollouts: int = 16,
    seed: int = DEFAULT_SEED, bonus: BonusFn | None = None,
) -> dict[str, Any]:
    """The critic's error on each strategy's chosen tasks and on the own z (module docstring);
    ``bonus``: the soft critic's per-step term, added to V_MC (:func:`mc_values`).

    ``trajectories[j]`` was reset with ``reset_seeds[j]``; the Monte-Carlo rollouts of its
    tasks are reset with the same seed. Returns ``{"n", "k", "n_rollouts", "gamma",
    "s0_max_abs_diff", "strategies": {name: {value_hat_mean, value_mc_mean, bias_mean,
    bias_se, advantage_hat_mean, advantage_mc_mean, return_mean}}}`` with the row
    :data:`OWN` last; ``s0_max_abs_diff`` checks that the rollouts started where the
    trajectories did (0 for the point families, whose reset is fixed)."""
    from taskrl.data.trajectory import discounted_returns

    check_arguments(strategies, k, 0)
    if n_rollouts < 1:
        raise TaskRLError(f"the Monte-Carlo value needs n_rollouts >= 1, got {n_rollouts}")
    if len(trajectories) != len(reset_seeds) or not trajectories:
        raise TaskRLError(f"value_error needs one reset seed per trajectory, got "
                          f"{len(trajectories)} trajectories and {len(reset_seeds)} seeds")
    chosen, _ = choose_tasks(family, trajectories, gamma, strategies, value_fn, k, 0, seed)
    chosen[OWN] = np.stack([t.z for t in trajectories]).astype(np.float32)
    s0 = np.stack([t.obs[0] for t in trajectories]).astype(np.float32)
    out: dict[str, Any] = {}
    s0_diff = 0.0
    for name, tasks in chosen.items():
        ret = np.array([
            float(discounted_returns(family, t.obs[None], t.actions[None], t.next_obs[None],
                                     np.ones((1, len(t)), np.float32), z[None], gamma)[0, 0])
            for t, z in zip(trajectories, tasks, strict=True)])
        v_hat = np.asarray(value_fn(s0, tasks), np.float64)
        v_mc, _, starts = mc_values(make_env, act, tasks, reset_seeds, gamma, n_rollouts,
                                    bonus=bonus)
        out[name] = _summary(v_hat, v_mc, ret)
        s0_diff = max(s0_diff, float(np.max(np.abs(starts - s0[:, None]))))
    return {"n": len(trajectories), "k": k, "n_rollouts": n_rollouts, "gamma": gamma,
            "seed": seed, "soft": bonus is not None, "s0_max_abs_diff": s0_diff,
            "strategies": out}


def value_error_of_run(run_dir: Path | str, n_tasks: int = 200, k: int = 100,
                       n_rollouts: int = 16, strategies: Sequence[str] = DEFAULT_STRATEGIES,
                       seed: int = DEFAULT_SEED) -> dict[str, Any]:
    """:func:`value_error` on the newest checkpoint of the hindsight run in ``run_dir``
    (opened read-only): its stochastic policy on ``n_tasks`` tasks z ~ T (drawn with
    ``seed``), its V(s, z), its γ, and its entropy bonus where it has one (SAC: the Monte-Carlo
    value is then the soft value its critic estimates). The rollouts continue with the policy
    the critic evaluates: the stochastic one (SAC), or the deterministic one for agents whose
    ``stochastic_critic_policy`` is false (TD3)."""
    from taskrl.config import GHConfig
    from taskrl.run import Run, load_config
    from taskrl.tasks.registry import make_family

    if n_tasks < 2:
        raise TaskRLError(f"--tasks must be >= 2 (a standard error needs two), got {n_tasks}")
    check_arguments(strategies, k, 0)
    config = load_config(Path(run_dir))
    if not isinstance(config, GHConfig):
        raise TaskRLError(f"{run_dir} is a {config.algo} run; the value-error analysis needs a "
                          "Generalized Hindsight run (a gh-* preset)")
    run = Run.open(Path(run_dir))
    try:
        family, agent = run.trainer.family, run.trainer.agent
        rng = np.random.default_rng(seed)
        tasks = family.sample_tasks(rng, n_tasks)

        def act(obs: np.ndarray, z: np.ndarray, deterministic: bool) -> np.ndarray:
            return agent.act(obs, z, rng, deterministic)

        def continuation(obs: np.ndarray, z: np.ndarray, deterministic: bool) -> np.ndarray:
            # The policy whose value the critic estimates: TD3's is μ, without its noise.
            return act(obs, z, deterministic or not stochastic)

        stochastic = bool(getattr(agent, "stochastic_critic_policy", True))

        def make_env() -> Any:
            return make_family(config.env)

        trajs = rollout_tasks(make_env, lambda o, z: act(o, z, False), tasks, seed=seed)
        res = value_error(family, trajs, [seed + j for j in range(n_tasks)], config.gamma,
                          agent.value, continuation, make_env, strategies, k, n_rollouts,
                          seed, bonus=getattr(agent, "entropy_bonus", None))
        env_steps = int(run.trainer.env_steps)
    finally:
        close = getattr(run.trainer, "close", None)
        if close is not None:
            close()
    res.update({"run_dir": str(run_dir), "env": config.env, "relabeler": config.relabeler,
                "agent": config.agent, "env_steps": env_steps,
                "continuation": "stochastic" if stochastic else "deterministic",
                "checkpoint": str(run.checkpoint)})
    return res


def value_error_markdown(res: dict[str, Any]) -> str:
    """One row per strategy (and the own z): V̂, V_MC, bias ± s.e., advantages."""
    source = f"{res['n']} trajectories"
    if "env" in res:
        source += (f" of `{res['env']}` (stochastic policy of a `{res['relabeler']}` run at "
                   f"{res['env_steps']} env steps)")
    lines = [
        "# The critic's error on the chosen tasks", "",
        (f"{source}; each strategy picks one of K = {res['k']} random candidates. V̂ = the "
         f"agent's V(s0, z); V_MC = mean discounted return (γ = {res['gamma']}) of "
         f"{res['n_rollouts']} rollouts from s0 (first action π_det"
         + ("; with the soft critic's entropy bonus −α log π from step 1" if res.get("soft")
            else "; rewards only") + "); bias = V̂ − V_MC "
         "(± standard error over trajectories). A selection bias shows as a bias below the "
         "`random` row's."),
        "",
        "| chosen by | V̂ | V_MC | bias | R(τ|z) − V̂ | R(τ|z) − V_MC |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for name, row in res["strategies"].items():
        lines.append(f"| {name} | {row['value_hat_mean']:.3f} | {row['value_mc_mean']:.3f} | "
                     f"{row['bias_mean']:+.3f} ± {row['bias_se']:.3f} | "
                     f"{row['advantage_hat_mean']:+.3f} | {row['advantage_mc_mean']:+.3f} |")
    return "\n".join(lines) + "\n"


def write_value_error(run_dir: Path | str, out: Path | str, n_tasks: int = 200, k: int = 100,
                      n_rollouts: int = 16, strategies: Sequence[str] = DEFAULT_STRATEGIES,
                      seed: int = DEFAULT_SEED, force: bool = False) -> AnalysisOutput:
    """:func:`value_error_of_run`, then ``value_error.{json,md}`` in ``out`` (never inside the
    run directory; existing files replaced only with ``force``)."""
    out_dir = results_dir(run_dir, out, "taskrl value-error")
    check_outputs(out_dir, ["value_error.json", "value_error.md"], force, "taskrl value-error")
    res = value_error_of_run(run_dir, n_tasks, k, n_rollouts, strategies, seed)
    md = value_error_markdown(res)
    json_path, md_path, _ = write_json_md(out_dir, "value_error", res, md)
    return AnalysisOutput(json_path, md_path, md, res)


__all__ = ["DEFAULT_STRATEGIES", "OWN", "mc_values", "value_error",
           "value_error_markdown", "value_error_of_run", "write_value_error"]
