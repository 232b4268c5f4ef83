"""Parity: each taskrl learner against a trusted peer, side by side in one run (issue 9).

Pairs (learner vs peer, env, default env-step budget):

    ppo-hopper             taskrl PPO   vs Stable-Baselines3 PPO   Hopper-v5             500k
    ppo-halfcheetah        taskrl PPO   vs Stable-Baselines3 PPO   HalfCheetah-v5        500k
    sac-halfcheetah        taskrl SAC   vs Stable-Baselines3 SAC   HalfCheetah-v5        100k
    vmpo-invertedpendulum  taskrl V-MPO vs taskrl PPO              InvertedPendulum-v5   100k
    vmpo-hopper            taskrl V-MPO vs taskrl PPO              Hopper-v5             1M
    vmpo-halfcheetah       taskrl V-MPO vs taskrl PPO              HalfCheetah-v5        1M
    ppo-cartpole           taskrl PPO   vs Stable-Baselines3 PPO   CartPole-v1           100k
    ppo-acrobot            taskrl PPO   vs Stable-Baselines3 PPO   Acrobot-v1            300k
    vmpo-cartpole          taskrl V-MPO vs taskrl PPO              CartPole-v1           100k
    vmpo-acrobot           taskrl V-MPO vs taskrl PPO              Acrobot-v1            300k

Every run is a trial on a sweep backend (``taskrl.sweeps``, ``--jobs`` at a time); a learner's
run and its peer's run of the same seed are queued next to each other, so they share the
machine's load. taskrl runs are ordinary ``taskrl train PRESET`` runs (presets ``ppo-hopper``,
``ppo-halfcheetah``, ``ppo-invertedpendulum``, ``vmpo-invertedpendulum``, ``vmpo-hopper``,
``vmpo-halfcheetah``, ``sac-halfcheetah``) with ``total_steps``, ``eval_every`` and ``eval_episodes`` set by this
script; a V-MPO pair's PPO peer run is the same run as the PPO pair's when budgets match (it is
trained once). Stable-Baselines3 runs get the taskrl preset's settings wherever SB3 has the
same setting (the JSON lists each mapping and what could not be mapped) and are evaluated like
taskrl: the deterministic policy, ``--eval-episodes`` episodes reset with seeds 10_000_000 + k,
every ``budget / --evals`` env steps and at step 0.

Results: ``benchmarks/results/<--name>.json`` / ``.md``: per pair and seed the eval return at
every checkpoint and the run's wall clock; per pair

- ``return_ratio_vs_peer = (T - R) / (P - R)``: T and P the final eval returns (mean over seeds)
  of taskrl and of the peer, R the mean return of uniformly random actions on the same eval
  episodes. Shifting by R keeps the ratio meaningful when returns are negative (HalfCheetah):
  1 = parity, 0 = no better than random, < 0 = worse than random; it is null when P <= R (the
  peer learned nothing). ``return_ratio_plain = T / P`` is given too when P > 0.
- ``return_ratio_ci95``: its 95 % percentile-bootstrap interval, each side's seeds resampled
  on their own (:func:`taskrl.report.stats.ratio_ci`): how much of a ratio the seed spread allows.
- ``mean_eval_over_checkpoints`` / ``peer_...``: each run's eval returns averaged over its
  checkpoints (step 0 included), then over seeds: how fast a learner gets there, not only where.
- ``within_peer_seed_spread``: min over the peer's seeds <= T <= max over them
  (``at_least_peer_seed_min``: T >= that min).
- ``kl_sigma_over_eps`` / ``kl_mu_over_eps`` (V-MPO pairs): KL_Σ / ε_Σ and KL_μ / ε_μ, each
  run's learner mean after the first 10 % of training (``vmpo_variants.summarise_run``), then
  the mean over seeds; the covariance bound counts as enforced when ``kl_sigma_over_eps`` ≤ 2
  (``goal_kl_sigma_over_eps<=2``; issue 31 asks for it beside ``goal_return_ratio>=0.8``).
- ``wallclock_ratio_vs_peer`` (SB3 pairs): mean wall clock of taskrl's runs / of SB3's runs,
  each the whole process (start-up, compilation, training and evaluation).

A comparison longer than one machine's session is built up over invocations: a finished run
summarised in the results file (``--name``) stands in for its run dir when that dir is not on this
machine (run dirs are not in git), if the file was made with the same ``--evals`` and
``--eval-episodes``; kept runs are marked ``kept_from`` (date, commit, CPU) in the JSON and named
in the markdown. A learner's run and its peer's run of one seed always come from one invocation
(a kept run whose partner has to be trained is trained again), so each seed's wall-clock pair is
measured side by side. A run is kept (from the file or from its dir here) only if it was
trained with the settings the run would get now — the resolved taskrl config, or SB3's kwargs and
wrappers — compared by a digest stored with it (``config_digest``); a preset changed since is
trained again. The digest covers settings, not code: after a change to a learner's code, use
``--fresh``, which trains everything not on this machine. Pairs not named by ``--pairs`` keep
their rows from the previous file (marked ``carried_from``), so a subset can be re-run alone.

    python benchmarks/parity.py --seeds 1 --jobs 1          # seed 0 (about 80 min on 2 cores)
    python benchmarks/parity.py --seeds 2 --jobs 1          # later: seed 1, seed 0 kept
    python benchmarks/parity.py                              # everything (many hours, 2 cores)
    python benchmarks/parity.py --pairs ppo-hopper --seeds 1 --steps-scale 0.01
    python benchmarks/parity.py --budget sac-halfcheetah=200000 --jobs 2
    python benchmarks/parity.py --estimate 20                # steps/s of each learner, ETA
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import os
import shutil
import subprocess
import sys
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from _results import RESULTS_DIR, marked_kept, previous_results, write_results

EVAL_SEED = 10_000_000  # taskrl.rollout.episodes.EVAL_SEED (the reset seeds of every evaluation)


@dataclass(frozen=True)
class Pair:
    name: str
    env: str
    learner: str
    """taskrl preset of the learner."""
    peer: str
    """``sb3-ppo`` / ``sb3-sac`` (Stable-Baselines3), or a taskrl preset."""
    steps: int

    @property
    def sb3(self) -> bool:
        return self.peer.startswith("sb3-")


PAIRS = {p.name: p for p in (
    Pair("ppo-hopper", "Hopper-v5", "ppo-hopper", "sb3-ppo", 500_000),
    Pair("ppo-halfcheetah", "HalfCheetah-v5", "ppo-halfcheetah", "sb3-ppo", 500_000),
    Pair("sac-halfcheetah", "HalfCheetah-v5", "sac-halfcheetah", "sb3-sac", 100_000),
    Pair("vmpo-invertedpendulum", "InvertedPendulum-v5", "vmpo-invertedpendulum",
         "ppo-invertedpendulum", 100_000),
    Pair("vmpo-hopper", "Hopper-v5", "vmpo-hopper", "ppo-hopper", 1_000_000),
    Pair("vmpo-halfcheetah", "HalfCheetah-v5", "vmpo-halfcheetah", "ppo-halfcheetah", 1_000_000),
    Pair("ppo-cartpole", "CartPole-v1", "ppo-cartpole", "sb3-ppo", 100_000),
    Pair("ppo-acrobot", "Acrobot-v1", "ppo-acrobot", "sb3-ppo", 300_000),
    Pair("vmpo-cartpole", "CartPole-v1", "vmpo-cartpole", "ppo-cartpole", 100_000),
    Pair("vmpo-acrobot", "Acrobot-v1", "vmpo-acrobot", "ppo-acrobot", 300_000),
)}


# ---- taskrl side ------------------------------------------------------------------------
def taskrl_config(preset: str, overrides: list[str]) -> Any:
    from taskrl.config import apply_overrides
    from taskrl.presets import get_preset

    return apply_overrides(get_preset(preset), overrides)


def taskrl_overrides(preset: str, steps: int, evals: int, eval_episodes: int) -> list[str]:
    from dataclasses import fields

    from taskrl.presets import get_preset

    names = {f.name for f in fields(get_preset(preset))}
    every = max(1, steps // evals)
    out = [f"total_steps={steps}", f"eval_every={every}", f"checkpoint_every={every}"]
    if "eval_episodes" in names:
        out.append(f"eval_episodes={eval_episodes}")
    return out


def check_presets(pairs: list[Pair]) -> None:
    from taskrl.presets import PRESETS

    missing = sorted({p for pair in pairs for p in (pair.learner, pair.peer)
                      if not p.startswith("sb3-") and p not in PRESETS})
    if missing:
        ok = [p.name for p in PAIRS.values() if p.learner in PRESETS
              and (p.sb3 or p.peer in PRESETS)]
        raise SystemExit(f"parity: presets {', '.join(missing)} do not exist (yet); run a subset "
                         f"with --pairs {','.join(ok) or '...'}")


# ---- Stable-Baselines3 side ---------------------------------------------------------------
def sb3_settings(algo: str, cfg: Any) -> tuple[dict[str, Any], dict[str, Any], list[str]]:
    """(SB3 constructor kwargs, wrapper settings, notes) for the taskrl config ``cfg``.

    kwargs use only names and values JSON can carry; ``policy_kwargs.activation_fn`` is a name
    (``tanh`` / ``relu``) that the worker turns into the torch module."""
    notes: list[str] = []
    if algo == "ppo":
        batch = cfg.n_envs * cfg.rollout_length
        minibatch = cfg.minibatch_size or batch // cfg.n_minibatches
        kw: dict[str, Any] = {
            "n_steps": cfg.rollout_length, "batch_size": minibatch, "n_epochs": cfg.n_epochs,
            "gamma": cfg.gamma, "gae_lambda": cfg.gae_lambda, "clip_range": cfg.clip_eps,
            "clip_range_vf": cfg.value_clip, "learning_rate": cfg.lr,
            "ent_coef": cfg.entropy_coef,
            # SB3 weighs E[(V − R)²], taskrl's value_loss ½ E[(V − R)²]: the same total loss.
            "vf_coef": cfg.value_coef / 2,
            "max_grad_norm": cfg.max_grad_norm if cfg.max_grad_norm is not None else 1e10,
            "normalize_advantage": bool(cfg.scale_advantages),
            "policy_kwargs": {
                "net_arch": {"pi": list(cfg.policy_hidden), "vf": list(cfg.value_hidden)},
                "activation_fn": "tanh", "log_std_init": cfg.init_log_std,
                "ortho_init": bool(cfg.ortho_init),
                "optimizer_kwargs": {"eps": cfg.adam_eps},
            },
        }
        wrap = {"n_envs": cfg.n_envs, "normalize_obs": bool(getattr(cfg, "normalize_obs", False)),
                "obs_clip": float(getattr(cfg, "obs_clip", 10.0))}
        if cfg.max_grad_norm is None:
            notes.append("max_grad_norm None (no clipping) -> SB3 max_grad_norm 1e10")
        if not cfg.scale_advantages:
            notes.append("taskrl centres advantages without scaling; SB3 cannot centre only, "
                         "so normalize_advantage=False (neither centred nor scaled)")
        if getattr(cfg, "action_repeat", 1) != 1:
            notes.append(f"action_repeat {cfg.action_repeat} not mapped")
        notes.append("observation normaliser -> VecNormalize(norm_obs, norm_reward=False, "
                     "clip_obs=obs_clip), frozen for evaluation")
    elif algo == "sac":
        episodes = max(1, math.ceil(cfg.steps_per_loop / 1000))
        kw = {
            "learning_rate": cfg.lr, "buffer_size": cfg.replay_size,
            "learning_starts": cfg.warmup_steps, "batch_size": cfg.batch_size, "tau": cfg.tau,
            "gamma": cfg.gamma, "train_freq": [episodes, "episode"],
            "gradient_steps": cfg.updates_per_loop, "ent_coef": f"auto_{cfg.init_alpha}",
            "target_entropy": "auto" if cfg.target_entropy is None else cfg.target_entropy,
            "policy_kwargs": {"net_arch": {"pi": list(cfg.hidden), "qf": list(cfg.hidden)},
                              "activation_fn": "relu", "n_critics": 2},
        }
        wrap = {"n_envs": 1, "normalize_obs": False, "obs_clip": 10.0}
        notes.append(f"steps_per_loop {cfg.steps_per_loop} (taskrl rounds up to whole episodes) "
                     f"-> train_freq ({episodes}, 'episode') with 1000-step episodes; "
                     f"updates_per_loop -> gradient_steps {cfg.updates_per_loop}")
        notes.append("activation relu (taskrl's SAC MLPs) assumed; relabeler none")
    else:
        raise ValueError(algo)
    return kw, wrap, notes


def sb3_constructor_kwargs(kwargs: dict[str, Any]) -> tuple[dict[str, Any], dict[str, Any]]:
    """``(kw, policy_kwargs)`` for an SB3 model from :func:`sb3_settings`' JSON-safe kwargs: a
    copy without ``policy_kwargs`` (``train_freq`` back to the tuple SB3 takes), and those with
    the activation name (``tanh`` / ``relu``) turned into its torch module."""
    import torch

    kw = json.loads(json.dumps(kwargs))
    pk = kw.pop("policy_kwargs")
    pk["activation_fn"] = {"tanh": torch.nn.Tanh, "relu": torch.nn.ReLU}[pk["activation_fn"]]
    if "train_freq" in kw:
        kw["train_freq"] = tuple(kw["train_freq"])
    return kw, pk


def sb3_worker(spec_path: Path, classes: dict[str, Any] | None = None) -> int:
    """One Stable-Baselines3 run (a child process): ``metrics.jsonl`` in the run dir with
    ``env_steps`` / ``eval_return`` rows, as taskrl writes them. ``classes`` maps ``ppo`` /
    ``sac`` to the model class to build instead of SB3's own (``benchmarks/investigations/ppo_hybrid.py``)."""
    spec = json.loads(Path(spec_path).read_text())
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
    import gymnasium as gym
    import torch
    from stable_baselines3 import PPO, SAC
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import VecNormalize

    torch.set_num_threads(spec["torch_threads"])
    run_dir = Path(spec["run_dir"])
    kw, pk = sb3_constructor_kwargs(spec["kwargs"])
    wrap = spec["wrap"]
    venv = make_vec_env(spec["env"], n_envs=wrap["n_envs"], seed=spec["seed"])
    if wrap["normalize_obs"]:
        venv = VecNormalize(venv, norm_obs=True, norm_reward=False, clip_obs=wrap["obs_clip"])
    cls = {"ppo": PPO, "sac": SAC, **(classes or {})}[spec["algo"]]
    model = cls("MlpPolicy", venv, seed=spec["seed"], device="cpu", policy_kwargs=pk, verbose=0,
                **kw)
    eval_env = gym.make(spec["env"])
    metrics = run_dir / "metrics.jsonl"
    t0 = time.time()
    eval_s = 0.0

    def evaluate(steps: int) -> None:
        nonlocal eval_s
        te = time.time()
        returns = []
        for k in range(spec["eval_episodes"]):
            obs, _ = eval_env.reset(seed=EVAL_SEED + k)
            done, total = False, 0.0
            while not done:
                o = venv.normalize_obs(obs) if isinstance(venv, VecNormalize) else obs
                action, _ = model.predict(o, deterministic=True)
                obs, r, term, trunc, _ = eval_env.step(action)
                total += float(r)
                done = term or trunc
            returns.append(total)
        eval_s += time.time() - te
        row = {"env_steps": steps, "eval_return": float(np.mean(returns)),
               "eval_returns": returns, "wall_s": round(time.time() - t0, 2),
               "eval_s": round(eval_s, 2)}
        with open(metrics, "a") as f:
            f.write(json.dumps(row) + "\n")

    class Eval(BaseCallback):
        """Evaluates when a rollout starts: SB3 has then trained on everything collected so far
        (as taskrl's evaluation after a train loop has)."""

        def __init__(self) -> None:
            super().__init__()
            self.last = 0

        def _on_rollout_start(self) -> None:
            n = self.num_timesteps
            if n // spec["eval_every"] > self.last // spec["eval_every"] and n < spec["steps"]:
                evaluate(n)
            self.last = n

        def _on_step(self) -> bool:
            return True

    evaluate(0)
    model.learn(total_timesteps=spec["steps"], callback=Eval())
    evaluate(int(model.num_timesteps))
    return 0


# ---- the runs -----------------------------------------------------------------------------
@dataclass
class RunSpec:
    key: str
    learner: str
    """taskrl preset, or ``sb3-ppo`` / ``sb3-sac``."""
    env: str
    seed: int
    steps: int
    run_dir: Path
    mapped_from: str | None = None
    """SB3 runs: the taskrl preset whose settings they copy."""
    digest: str = ""
    """:func:`config_digest` of what the run is trained with (set by :func:`attach_digests`;
    empty: not checked)."""


def plan_runs(pairs: list[Pair], budgets: dict[str, int], seeds: list[int], root: Path
              ) -> tuple[dict[str, RunSpec], dict[str, list[tuple[str, str]]]]:
    """Every distinct run (keyed by learner, budget, seed) and, per pair, (learner key, peer
    key) per seed. Pairs are interleaved seed by seed so a learner and its peer run together."""
    runs: dict[str, RunSpec] = {}
    per_pair: dict[str, list[tuple[str, str]]] = {}

    def add(learner: str, env: str, steps: int, seed: int, mapped: str | None) -> str:
        tag = f"{learner}-{env}" if learner.startswith("sb3-") else learner
        key = f"{tag}/{steps}/seed{seed}"
        runs.setdefault(key, RunSpec(key, learner, env, seed, steps,
                                     root / tag / f"steps{steps}" / f"seed{seed}", mapped))
        return key

    for seed in seeds:
        for pair in pairs:
            steps = budgets[pair.name]
            a = add(pair.learner, pair.env, steps, seed, None)
            b = add(pair.peer, pair.env, steps, seed, pair.learner if pair.sb3 else None)
            per_pair.setdefault(pair.name, []).append((a, b))
    return runs, per_pair


DIGEST_FILE = "config_digest.txt"
"""Written into a run dir when the run ends: the digest of the settings it was trained with."""


def run_config(spec: RunSpec, evals: int, eval_episodes: int) -> dict[str, Any]:
    """Everything a run is trained with: taskrl's resolved config (preset, seed, budget,
    evaluation schedule), or SB3's algorithm, constructor kwargs, wrappers and schedule."""
    every = max(1, spec.steps // evals)
    if spec.learner.startswith("sb3-"):
        algo = spec.learner.removeprefix("sb3-")
        kw, wrap, _ = sb3_settings(algo, taskrl_config(spec.mapped_from, []))
        return {"algo": algo, "env": spec.env, "seed": spec.seed, "steps": spec.steps,
                "eval_every": every, "eval_episodes": eval_episodes, "kwargs": kw, "wrap": wrap}
    cfg = taskrl_config(spec.learner, [f"seed={spec.seed}", *taskrl_overrides(
        spec.learner, spec.steps, evals, eval_episodes)])
    return {"preset": spec.learner, "config": asdict(cfg)}


def config_digest(settings: dict[str, Any]) -> str:
    """A short hash of :func:`run_config`'s dict (canonical JSON)."""
    text = json.dumps(settings, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def attach_digests(runs: dict[str, RunSpec], evals: int, eval_episodes: int
                   ) -> dict[str, RunSpec]:
    """``runs`` with each spec's :attr:`RunSpec.digest` set from its current settings."""
    return {k: replace(spec, digest=config_digest(run_config(spec, evals, eval_episodes)))
            for k, spec in runs.items()}


def finished(spec: RunSpec) -> bool:
    """The run's dir holds a finished run trained with the spec's settings (a finished run of
    other settings — a preset changed since — is not: it is trained again)."""
    from taskrl.run import read_metrics

    rows = read_metrics(spec.run_dir) if spec.run_dir.exists() else []
    done = bool(rows) and rows[-1]["env_steps"] >= spec.steps and (spec.run_dir / "wall.json"
                                                                    ).exists()
    if not done or not spec.digest:
        return done
    stored = spec.run_dir / DIGEST_FILE
    return stored.exists() and stored.read_text().strip() == spec.digest


def run_key(summary: dict[str, Any]) -> str:
    """A run summary's key (``learner/steps/seed``; from its run dir ``ROOT/tag/stepsN/seedK``
    in files written before summaries carried it)."""
    if "key" in summary:
        return summary["key"]
    tag, steps, seed = Path(summary["run_dir"]).parts[-3:]
    return f"{tag}/{steps.removeprefix('steps')}/{seed}"


def file_origin(results: dict[str, Any]) -> dict[str, Any]:
    """A results file's date, commit and CPU: the ``kept_from`` / ``carried_from`` mark."""
    meta = results.get("meta") or {}
    return {"date": meta.get("date"), "git_commit": meta.get("git_commit"),
            "cpu": (meta.get("machine") or {}).get("cpu")}


def kept_runs(previous: dict[str, Any] | None, evals: int, eval_episodes: int
              ) -> dict[str, dict[str, Any]]:
    """Finished runs of the previous results file, by key, that may stand in for runs whose dirs
    are not on this machine (run dirs are not in git; a 3-seed comparison takes longer than a
    session): only from a file made with the same ``evals`` and ``eval_episodes``; each marked
    ``kept_from`` with that file's date, commit and CPU."""
    if not previous or previous.get("evals") != evals \
            or previous.get("eval_episodes") != eval_episodes:
        return {}
    origin = file_origin(previous)
    out: dict[str, dict[str, Any]] = {}
    for row in (previous.get("pairs") or {}).values():
        # a row the file carried from an older one was trained there: mark its runs with that
        summaries = {run_key(r): {**r, "key": run_key(r)}
                     for r in [*row.get("runs", []), *row.get("peer_runs", [])]}
        for key, run in marked_kept(summaries, row.get("carried_from", origin)).items():
            out.setdefault(key, run)
    return out


def usable_kept(runs: dict[str, RunSpec], per_pair: dict[str, list[tuple[str, str]]],
                kept: dict[str, dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """The kept summaries used for runs not finished on this machine. A learner's run and its
    peer's run of one seed always come from the same invocation (their wall clocks are
    compared): a kept run whose partner must be trained is trained again too. A kept summary
    of other settings than the spec's (or of none: files written before summaries carried a
    ``config_digest``) is not used."""
    use = {k: kept[k] for k, spec in runs.items() if k in kept and not finished(spec)
           and (not spec.digest or kept[k].get("config_digest") == spec.digest)}
    changed = True
    while changed:
        changed = False
        for pairs in per_pair.values():
            for a, b in pairs:
                for mine, other in ((a, b), (b, a)):
                    if mine in use and other not in use and not finished(runs[other]):
                        del use[mine]
                        changed = True
    return use


def make_trials(runs: dict[str, RunSpec], evals: int, eval_episodes: int, torch_threads: int,
                kept: dict[str, dict[str, Any]] | None = None
                ) -> tuple[list[Any], dict[str, Any]]:
    from taskrl.sweeps import Trial

    trials, settings = [], {}
    for key, spec in runs.items():
        if spec.learner.startswith("sb3-"):
            algo = spec.learner.removeprefix("sb3-")
            cfg = taskrl_config(spec.mapped_from, [])
            kw, wrap, notes = sb3_settings(algo, cfg)
            settings[key] = {"algo": algo, "copied_from_preset": spec.mapped_from,
                             "kwargs": kw, "wrap": wrap, "notes": notes}
        if finished(spec) or key in (kept or {}):
            continue
        if spec.run_dir.exists():
            shutil.rmtree(spec.run_dir)  # unfinished: start again (the budget is in the path)
        log = spec.run_dir.parent / f"seed{spec.seed}.log"
        if spec.learner.startswith("sb3-"):
            spec.run_dir.mkdir(parents=True)
            every = max(1, spec.steps // evals)
            sp = {"algo": settings[key]["algo"], "env": spec.env, "seed": spec.seed,
                  "steps": spec.steps, "eval_every": every, "eval_episodes": eval_episodes,
                  "run_dir": str(spec.run_dir), "torch_threads": torch_threads,
                  "kwargs": settings[key]["kwargs"], "wrap": settings[key]["wrap"]}
            (spec.run_dir / "peer.json").write_text(json.dumps(sp, indent=2))
            trials.append(Trial(spec.run_dir, command=(
                sys.executable, str(Path(__file__).resolve()), "--sb3-worker",
                str(spec.run_dir / "peer.json")), log=log, name=key))
        else:
            trials.append(Trial(spec.run_dir, preset=spec.learner, overrides=(
                f"seed={spec.seed}", *taskrl_overrides(spec.learner, spec.steps, evals,
                                                       eval_episodes)), log=log, name=key))
    return trials, settings


def random_return(env_id: str, episodes: int) -> float:
    """Mean return of uniformly random actions on the evaluation episodes (reset seeds
    EVAL_SEED + k; action-space sampling seeded by k)."""
    import gymnasium as gym

    env = gym.make(env_id)
    env.action_space.seed(0)
    out = []
    for k in range(episodes):
        env.reset(seed=EVAL_SEED + k)
        done, total = False, 0.0
        while not done:
            _, r, term, trunc, _ = env.step(env.action_space.sample())
            total += float(r)
            done = term or trunc
        out.append(total)
    env.close()
    return float(np.mean(out))


def run_summary(spec: RunSpec) -> dict[str, Any]:
    from taskrl.run import read_metrics

    rows = [r for r in read_metrics(spec.run_dir) if r.get("eval_return") is not None]
    wall = json.loads((spec.run_dir / "wall.json").read_text())
    learner = {}
    if spec.learner.startswith("vmpo-"):  # the KL bounds, against the preset's ε
        from vmpo_variants import constraint_ratios

        cfg = taskrl_config(spec.learner, [])
        means = constraint_ratios(read_metrics(spec.run_dir), spec.steps, cfg.eps_alpha_sigma,
                                  cfg.eps_alpha_mu)
        learner = {k: means[k] for k in ("kl_sigma_over_eps", "kl_mu_over_eps")}
    return {**learner, "key": spec.key, "seed": spec.seed, "run_dir": str(spec.run_dir),
            "config_digest": spec.digest, "wall_clock_s": wall["wall_s"],
            "final_env_steps": rows[-1]["env_steps"], "final_eval_return": rows[-1]["eval_return"],
            "checkpoints": [{"env_steps": r["env_steps"], "eval_return": r["eval_return"]}
                            for r in rows]}


def summarise(pairs: list[Pair], runs: dict[str, RunSpec],
              per_pair: dict[str, list[tuple[str, str]]], eval_episodes: int,
              settings: dict[str, Any], kept: dict[str, dict[str, Any]] | None = None
              ) -> dict[str, Any]:
    """Per pair the rows described in the module docstring; a run in ``kept`` (its dir not on
    this machine: :func:`usable_kept`) is summarised from there, marked ``kept_from``."""
    from taskrl.report.stats import ratio_ci

    kept = kept or {}
    out: dict[str, Any] = {}
    randoms: dict[str, float] = {}

    def summary(key: str) -> dict[str, Any]:
        return kept[key] if key in kept and not finished(runs[key]) else run_summary(runs[key])

    for pair in pairs:
        keys = per_pair[pair.name]
        ours = [summary(a) for a, _ in keys]
        peer = [summary(b) for _, b in keys]
        of = np.array([r["final_eval_return"] for r in ours])
        t = float(of.mean())
        pf = np.array([r["final_eval_return"] for r in peer])
        p = float(pf.mean())
        if pair.env not in randoms:
            randoms[pair.env] = random_return(pair.env, eval_episodes)
        rnd = randoms[pair.env]
        row: dict[str, Any] = {
            "env": pair.env, "learner": f"taskrl {pair.learner}",
            "peer": ("Stable-Baselines3 " + pair.peer.removeprefix("sb3-").upper()) if pair.sb3
            else f"taskrl {pair.peer}", "env_steps": runs[keys[0][0]].steps,
            "seeds": [runs[a].seed for a, _ in keys],
            "final_eval_return_mean": t,
            "final_eval_return_std": float(of.std()),
            "peer_final_eval_return_mean": p, "peer_final_eval_return_std": float(pf.std()),
            "peer_final_eval_return_min": float(pf.min()),
            "peer_final_eval_return_max": float(pf.max()),
            "random_policy_return": rnd,
            "return_ratio_vs_peer": (t - rnd) / (p - rnd) if p > rnd else None,
            "return_ratio_ci95": list(ratio_ci(of, pf, offset=rnd)[1:]) if p > rnd else None,
            "return_ratio_plain": t / p if p > 0 else None,
            "within_peer_seed_spread": bool(pf.min() <= t <= pf.max()),
            "at_least_peer_seed_min": bool(t >= pf.min()),
            "mean_eval_over_checkpoints": float(np.mean(
                [np.mean([c["eval_return"] for c in r["checkpoints"]]) for r in ours])),
            "peer_mean_eval_over_checkpoints": float(np.mean(
                [np.mean([c["eval_return"] for c in r["checkpoints"]]) for r in peer])),
            "wall_clock_s_mean": float(np.mean([r["wall_clock_s"] for r in ours])),
            "peer_wall_clock_s_mean": float(np.mean([r["wall_clock_s"] for r in peer])),
            "runs": ours, "peer_runs": peer,
        }
        if pair.sb3:
            row["wallclock_ratio_vs_peer"] = row["wall_clock_s_mean"] / row["peer_wall_clock_s_mean"]
            row["peer_settings"] = settings[keys[0][1]]
        ratio = row["return_ratio_vs_peer"]
        row["goal_return_ratio>=0.9"] = None if ratio is None else ratio >= 0.9
        if pair.learner.startswith("vmpo-"):
            for name in ("kl_sigma_over_eps", "kl_mu_over_eps"):
                vals = [r[name] for r in ours if r.get(name) is not None]
                row[name] = float(np.mean(vals)) if len(vals) == len(ours) else None
            kl = row["kl_sigma_over_eps"]
            row["goal_return_ratio>=0.8"] = None if ratio is None else ratio >= 0.8
            row["goal_kl_sigma_over_eps<=2"] = None if kl is None else kl <= 2
        if pair.sb3:
            row["goal_wallclock_ratio<=0.5"] = row["wallclock_ratio_vs_peer"] <= 0.5
        out[pair.name] = row
    return out


def carried_over(previous: dict[str, Any] | None, selected: list[str],
                 known: dict[str, Any]) -> dict[str, Any]:
    """The rows of the previous results file for pairs not run by this invocation, unchanged
    but marked ``carried_from`` (its date, commit and CPU; a row carried before keeps its
    mark), so running a subset of pairs updates those rows and keeps the others."""
    if not previous:
        return {}
    origin = file_origin(previous)
    return {name: {**row, "carried_from": row.get("carried_from", origin)}
            for name, row in (previous.get("pairs") or {}).items()
            if name not in selected and name in known}


def markdown(res: dict[str, Any]) -> str:
    def f(x: Any, d: int = 1) -> str:
        return "—" if x is None else f"{x:.{d}f}"

    def ci(interval: list[float] | None) -> str:
        return "" if interval is None else f" [{interval[0]:.2f}, {interval[1]:.2f}]"

    lines = [(f"Seeds {res['seeds']}, {res['eval_episodes']} deterministic evaluation episodes "
              f"per checkpoint, {res['jobs']} runs at a time on the `{res['backend']}` sweep "
              "backend. Ratio = (taskrl − random) / (peer − random) of the final eval returns "
              "(means over seeds).")]
    origins = sorted({(k["date"], k["git_commit"] or "?", k["cpu"] or "?")
                      for r in res["pairs"].values() for run in [*r["runs"], *r["peer_runs"]]
                      if (k := run.get("kept_from"))})
    carried = sorted(n for n, r in res["pairs"].items() if r.get("carried_from"))
    if carried:
        lines[0] += (" Rows carried unchanged from the previous results file (pairs not run by "
                     "the last invocation; their own seeds): " + ", ".join(
                         f"{n} ({res['pairs'][n]['carried_from']['date']})" for n in carried)
                     + ".")
    if origins:
        lines[0] += (" Runs kept from earlier results files (their run dirs were not on this "
                     "machine; each with its partner run): " + "; ".join(
                         f"{d} (commit {c[:7]}, {cpu})" for d, c, cpu in origins) + ".")
    lines += ["",
             ("| pair | env | env steps | taskrl final (mean ± std) | peer | peer final "
              "(mean ± std, [min, max]) | random | return ratio | within peer spread | "
              "wall clock taskrl / peer (s) | wall-clock ratio | KL_Σ / ε_Σ |"),
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for name, r in res["pairs"].items():
        lines.append(
            f"| {name} | {r['env']} | {r['env_steps']} | {f(r['final_eval_return_mean'])} ± "
            f"{f(r['final_eval_return_std'])} | {r['peer']} | "
            f"{f(r['peer_final_eval_return_mean'])} ± {f(r['peer_final_eval_return_std'])} "
            f"[{f(r['peer_final_eval_return_min'])}, {f(r['peer_final_eval_return_max'])}] | "
            f"{f(r['random_policy_return'])} | {f(r['return_ratio_vs_peer'], 2)}"
            f"{ci(r.get('return_ratio_ci95'))} | "
            f"{'yes' if r['within_peer_seed_spread'] else 'no'} | "
            f"{f(r['wall_clock_s_mean'], 0)} / {f(r['peer_wall_clock_s_mean'], 0)} | "
            f"{f(r.get('wallclock_ratio_vs_peer'), 2)} | {f(r.get('kl_sigma_over_eps'), 2)} |")
    return "\n".join(lines)


# ---- throughput estimate ------------------------------------------------------------------
def measure(learner: str, env: str, seconds: float, eval_episodes: int, torch_threads: int
            ) -> dict[str, Any]:
    """Env steps/s of one learner after its start-up (compilation, SAC warm-up) and the time of
    one evaluation, measured in this process for about ``seconds``."""
    t_start = time.time()
    if learner.startswith("sb3-"):
        return _measure_sb3(learner, env, seconds, eval_episodes, torch_threads, t_start)
    from taskrl.trainers import make_trainer

    cfg = taskrl_config(learner, [f"total_steps={10**9}",
                                  *taskrl_overrides(learner, 10**9, 1, eval_episodes)[3:]])
    tr = make_trainer(cfg)
    warm = getattr(cfg, "warmup_steps", 0)
    loops = 0
    while loops < 2 or tr.env_steps <= warm:
        tr.train_loop()
        loops += 1
    startup_s = time.time() - t_start
    s0, t0 = tr.env_steps, time.time()
    while time.time() - t0 < seconds:
        tr.train_loop()
    rate = (tr.env_steps - s0) / (time.time() - t0)
    te = time.time()
    tr.evaluate()
    out = {"steps_per_s": rate, "eval_s": time.time() - te, "startup_s": startup_s,
           "measured_steps": tr.env_steps - s0}
    if hasattr(tr, "close"):
        tr.close()
    return out


def _measure_sb3(learner: str, env: str, seconds: float, eval_episodes: int,
                 torch_threads: int, t_start: float) -> dict[str, Any]:
    import torch
    from stable_baselines3 import PPO, SAC
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import VecNormalize

    pair = next(p for p in PAIRS.values() if p.peer == learner and p.env == env)
    algo = learner.removeprefix("sb3-")
    settings, wrap, _ = sb3_settings(algo, taskrl_config(pair.learner, []))
    torch.set_num_threads(torch_threads)
    kw, pk = sb3_constructor_kwargs(settings)
    venv = make_vec_env(env, n_envs=wrap["n_envs"], seed=0)
    if wrap["normalize_obs"]:
        venv = VecNormalize(venv, norm_obs=True, norm_reward=False, clip_obs=wrap["obs_clip"])
    model = {"ppo": PPO, "sac": SAC}[algo]("MlpPolicy", venv, seed=0, device="cpu",
                                           policy_kwargs=pk, **kw)
    ready_after = kw.get("learning_starts", 0) + 2 * wrap["n_envs"] * kw.get("n_steps", 500)
    ready: list[tuple[float, int]] = []
    last: list[tuple[float, int]] = []

    class Stop(BaseCallback):
        def _on_step(self) -> bool:
            now, n = time.time(), self.num_timesteps
            if not ready:
                if n >= ready_after:
                    ready.append((now, n))
                return True
            last[:] = [(now, n)]
            return now - ready[0][0] < seconds

    model.learn(total_timesteps=10**9, callback=Stop())
    (ta, sa), (tb, sb) = ready[0], last[0]
    return {"steps_per_s": (sb - sa) / max(tb - ta, 1e-9), "startup_s": ta - t_start,
            "measured_steps": sb - sa, "eval_s": None}


def estimate(args: argparse.Namespace, pairs: list[Pair], budgets: dict[str, int]) -> None:
    runs, _ = plan_runs(pairs, budgets, [0], Path("/nonexistent"))
    learners = sorted({(r.learner, r.env) for r in runs.values()})
    rates: dict[str, Any] = {}
    for learner, env in learners:
        key = f"{learner}@{env}"
        print(f"measuring {key} for {args.estimate:.0f} s ...", flush=True)
        proc = subprocess.run(
            [sys.executable, str(Path(__file__).resolve()), "--measure-one", learner, env,
             str(args.estimate), str(args.eval_episodes), str(args.torch_threads)],
            capture_output=True, text=True, check=False)
        if proc.returncode != 0:
            rates[key] = {"error": proc.stderr.strip().splitlines()[-1:]}
            print(f"  failed: {rates[key]['error']}", flush=True)
            continue
        rates[key] = json.loads(proc.stdout.strip().splitlines()[-1])
        print(f"  {rates[key]['steps_per_s']:.0f} env steps/s", flush=True)
    total_s = 0.0
    per_run = {}
    for spec in runs.values():
        r = rates.get(f"{spec.learner}@{spec.env}", {})
        if "steps_per_s" not in r:
            continue
        eval_s = r["eval_s"] if r.get("eval_s") is not None else 0.0
        s = r["startup_s"] + spec.steps / r["steps_per_s"] + (args.evals + 1) * eval_s
        per_run[spec.key] = s
        total_s += s * len(args.seed_list)
    res = {"seconds_each": args.estimate, "rates_one_process": rates,
           "estimated_run_s": per_run, "seeds": len(args.seed_list), "jobs": args.jobs,
           "estimated_total_cpu_serial_s": total_s,
           "note": ("one learner alone per measurement; the serial sum assumes each run at its "
                    "measured rate; with --jobs runs on a 2-core machine they contend for the "
                    "cores, so the wall clock is between serial / jobs and serial")}
    write_results(args.name + "_estimate", res, out_dir=args.out_dir, markdown="\n".join(
        ["| learner | steps/s | start-up s | eval s |", "|---|---|---|---|"]
        + [f"| {k} | {v.get('steps_per_s', float('nan')):.0f} | "
           f"{v.get('startup_s', float('nan')):.0f} | {v.get('eval_s') or 0:.1f} |"
           for k, v in rates.items() if "steps_per_s" in v]
        + ["", f"Estimated serial time of the whole benchmark: {total_s / 3600:.1f} h."]))
    print(json.dumps(res, indent=1))


# ---- main ---------------------------------------------------------------------------------
def parse_args(argv: list[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--pairs", default=",".join(PAIRS),
                   help=f"comma-separated subset of: {', '.join(PAIRS)}")
    p.add_argument("--seeds", type=int, default=3)
    p.add_argument("--first-seed", type=int, default=0)
    p.add_argument("--steps-scale", type=float, default=1.0,
                   help="multiply every pair's default budget (e.g. 0.01 for a smoke run)")
    p.add_argument("--budget", action="append", default=[], metavar="PAIR=STEPS",
                   help="env-step budget of one pair (after --steps-scale)")
    p.add_argument("--evals", type=int, default=10, help="evaluations after the one at step 0")
    p.add_argument("--eval-episodes", type=int, default=5)
    p.add_argument("--jobs", type=int, default=2, help="runs at a time")
    p.add_argument("--backend", default="local", help="sweep backend (taskrl list)")
    p.add_argument("--torch-threads", type=int, default=None,
                   help="torch threads of an SB3 run (default: cores / jobs)")
    p.add_argument("--root", default="runs/bench-parity")
    p.add_argument("--fresh", action="store_true",
                   help="train every run whose dir is not here (default: a finished run of the "
                   "results file stands in for it, marked kept_from)")
    p.add_argument("--name", default="parity", help="name of the result files")
    p.add_argument("--out-dir", type=Path, default=RESULTS_DIR, help="where the result files go")
    p.add_argument("--estimate", type=float, default=None, metavar="SECONDS",
                   help="only measure each learner's env steps/s for SECONDS and estimate the "
                   "full benchmark's time")
    p.add_argument("--sb3-worker", default=None, help=argparse.SUPPRESS)
    p.add_argument("--measure-one", nargs=5, default=None, help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    args.seed_list = list(range(args.first_seed, args.first_seed + args.seeds))
    if args.torch_threads is None:
        args.torch_threads = max(1, (os.cpu_count() or 2) // max(1, args.jobs))
    return args


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    if args.sb3_worker:
        return sb3_worker(Path(args.sb3_worker))
    if args.measure_one:
        learner, env, seconds, episodes, threads = args.measure_one
        print(json.dumps(measure(learner, env, float(seconds), int(episodes), int(threads))))
        return 0
    names = [n.strip() for n in args.pairs.split(",") if n.strip()]
    unknown = [n for n in names if n not in PAIRS]
    if unknown:
        raise SystemExit(f"parity: unknown pair(s) {unknown}; valid: {', '.join(PAIRS)}")
    pairs = [PAIRS[n] for n in names]
    budgets = {p.name: max(1, int(p.steps * args.steps_scale)) for p in pairs}
    for item in args.budget:
        name, _, steps = item.partition("=")
        if name not in budgets or not steps.isdigit():
            raise SystemExit(f"parity: --budget {item!r}: want PAIR=STEPS with PAIR one of "
                             f"{', '.join(budgets)}")
        budgets[name] = int(steps)
    check_presets(pairs)
    if any(p.sb3 for p in pairs):
        try:
            import stable_baselines3  # noqa: F401
        except ImportError:
            raise SystemExit("parity: Stable-Baselines3 is not installed; "
                             "pip install torch==2.13.0 && pip install -e '.[bench]'") from None
    if args.estimate is not None:
        estimate(args, pairs, budgets)
        return 0

    from taskrl.registry import SWEEP_BACKENDS
    from taskrl.sweeps import TrialState, run_trials

    root = Path(args.root)
    runs, per_pair = plan_runs(pairs, budgets, args.seed_list, root)
    runs = attach_digests(runs, args.evals, args.eval_episodes)
    previous = previous_results(args.name, args.out_dir)
    candidates = {} if args.fresh else kept_runs(previous, args.evals, args.eval_episodes)
    kept = usable_kept(runs, per_pair, candidates)
    stale = sorted(k for k in runs if k in candidates and k not in kept and not finished(runs[k])
                   and candidates[k].get("config_digest") != runs[k].digest)
    trials, settings = make_trials(runs, args.evals, args.eval_episodes, args.torch_threads,
                                   kept)
    print(f"parity: {len(trials)} runs to train ({len(runs) - len(trials) - len(kept)} already "
          f"finished here, {len(kept)} kept from {args.name}.json"
          + (f"; {len(stale)} there trained with other settings: {', '.join(stale)}"
             if stale else "") + ")", flush=True)
    t0 = time.time()
    by_dir = {spec.run_dir: spec for spec in runs.values()}

    def record_wall(r: Any) -> None:  # as each run ends, so a later kill loses nothing
        (r.trial.run_dir / "wall.json").write_text(json.dumps({"wall_s": r.wall_s}))
        (r.trial.run_dir / DIGEST_FILE).write_text(by_dir[Path(r.trial.run_dir)].digest)

    results = run_trials(SWEEP_BACKENDS.make(args.backend, jobs=args.jobs), trials,
                         on_done=record_wall)
    failed = [r for r in results if r.state is not TrialState.DONE]
    if failed:
        raise SystemExit("parity: runs failed: " + "; ".join(
            f"{r.trial.name} ({r.error})" for r in failed))
    res = {"seeds": args.seed_list, "budgets": budgets, "evals": args.evals,
           "eval_episodes": args.eval_episodes, "jobs": args.jobs, "backend": args.backend,
           "torch_threads_per_sb3_run": args.torch_threads,
           "runs_trained_by_this_invocation": len(trials),
           "runs_kept_from_results_file": sorted(kept),
           "wall_clock_s_of_this_invocation": round(time.time() - t0, 1),
           "definitions": {
               "return_ratio_vs_peer": "(T - R) / (P - R); T, P final eval return means over "
               "seeds of taskrl and the peer, R uniform-random-action return on the same eval "
               "episodes; null when P <= R",
               "return_ratio_ci95": "95 % percentile-bootstrap interval of the return ratio, "
               "taskrl's and the peer's seeds resampled on their own (report.stats.ratio_ci)",
               "return_ratio_plain": "T / P, null when P <= 0",
               "within_peer_seed_spread": "min_seeds(P) <= T <= max_seeds(P)",
               "wallclock_ratio_vs_peer": "mean wall clock of taskrl's runs / of the peer's "
               "(whole process: start-up, compilation, training, evaluation), runs queued "
               "side by side on the sweep backend"},
           "pairs": carried_over(previous, names, PAIRS) | summarise(
               pairs, runs, per_pair, args.eval_episodes, settings, kept)}
    res["pairs"] = {n: res["pairs"][n] for n in PAIRS if n in res["pairs"]}
    write_results(args.name, res, markdown(res), out_dir=args.out_dir)
    print(markdown(res))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
