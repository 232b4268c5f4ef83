"""Where does taskrl's PPO fall behind SB3's on Hopper-v5: in the update or in the collection?

``benchmarks/ppo_update_vs_sb3.py`` shows the two updates equal on one rollout. Over a whole
run, though, taskrl's ``ppo-hopper`` ends behind SB3's PPO at the same settings (issue 9,
BENCHMARKS.md "Learner parity"). This benchmark splits the run in two halves:

* ``sb3-collect+taskrl-update``: SB3's ``PPO`` does everything (its ``VecNormalize``, its env
  wrappers, its action sampling, its time-limit bootstrap, its rollout buffer, its evaluation),
  except that :meth:`TaskrlUpdatePPO.train` hands each rollout to taskrl's
  :class:`~taskrl.agents.ppo.agent.PPOAgent` (observation normaliser off: SB3's buffer is
  already normalised; the truncation bootstrap already in the rewards) and copies the updated
  weights back into SB3's policy. The agent starts from SB3's initial weights and keeps its
  own Adam state and minibatch permutations from rollout to rollout.
* ``sb3``: SB3's PPO unchanged, in the same invocation (``--arms``).
* ``taskrl-collect+sb3-update``: the other way round. taskrl's ``PPOTrainer`` collects and
  evaluates (its sampler, its once-per-rollout normaliser, its noise), and each rollout,
  normalised with the statistics it was collected with, goes into an SB3 ``PPO``'s buffer the
  way ``collect_rollouts`` writes it (``ppo_update_vs_sb3.fill_sb3_buffer``); SB3's ``train()``
  updates and its weights are copied into taskrl's agent. Starts from SB3's initial weights.
* ``taskrl``: ``taskrl train <preset>`` with parity's overrides (its own sampler, normaliser
  and evaluation). taskrl's runs repeat bit for bit, so the finals of seeds already trained by
  ``parity.py`` are also read from ``parity.json`` / ``parity_hopper_seeds23.json``. If the hybrid ends
where SB3 ends, the gap is on taskrl's collection side (sampler, normaliser schedule,
evaluation); if it ends where taskrl ends, in what the update does over many rollouts.

Settings: ``parity.sb3_settings`` of the preset (the parity run's SB3 side), 500k env steps,
10 evaluations of 5 deterministic episodes, reset seeds ``parity.EVAL_SEED + k``.

    python benchmarks/investigations/ppo_hybrid.py --seeds 4 --jobs 2          # ≈ 45 min on 2 cores
    python benchmarks/investigations/ppo_hybrid.py --seeds 1 --steps 8192 --evals 2 --name ppo_hybrid_smoke
    python benchmarks/investigations/ppo_hybrid.py --pool      # every recorded run per arm, CIs, t-tests
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import sys
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from _results import RESULTS_DIR, write_results

HYBRID, SB3, TASKRL = "sb3-collect+taskrl-update", "sb3", "taskrl"
REVERSE = "taskrl-collect+sb3-update"
POOLED = "ppo_hybrid_pooled"
"""Name of the ``--pool`` results (not itself a source of runs)."""


def taskrl_update_ppo(preset: str, **overrides: Any) -> type:
    """An SB3 ``PPO`` subclass whose ``train()`` is taskrl's PPO update (module docstring),
    with the preset's PPO settings (``overrides``: config fields to change, e.g. for a check
    with one minibatch)."""
    import torch
    from ppo_update_vs_sb3 import _copy_weights
    from stable_baselines3 import PPO

    from taskrl.agents.ppo.agent import PPOAgent, PPOHyperparams
    from taskrl.config import section
    from taskrl.presets import get_preset

    cfg = replace(get_preset(preset), normalize_obs=False, **overrides)

    class TaskrlUpdatePPO(PPO):
        def _setup_model(self) -> None:
            super()._setup_model()
            obs_dim = int(np.prod(self.observation_space.shape))
            self.taskrl_agent = PPOAgent(obs_dim, self.action_space.shape[0],
                                         section(cfg, PPOHyperparams), seed=self.seed or 0)
            pol, val = _copy_weights(self.policy)
            agent = self.taskrl_agent
            agent.state = agent.state._replace(policy=pol, value=val,
                                               opt_state=agent.opt.init((pol, val)))

        def train(self) -> None:
            buf = self.rollout_buffer
            # SB3 marks episode *starts*; taskrl's `dones[t]`: the episode ended after step t.
            dones = np.concatenate([buf.episode_starts[1:],
                                    np.asarray(self._last_episode_starts, np.float32)[None]])
            rollout = {"obs": buf.observations, "actions": buf.actions,
                       "log_probs": buf.log_probs, "values": buf.values,
                       "rewards": buf.rewards, "dones": dones,
                       "last_obs": np.asarray(self._last_obs, np.float32)}
            metrics = self.taskrl_agent.update(rollout)
            self._load_taskrl_weights()
            self._n_updates += self.n_epochs
            for k in ("clip_fraction", "approx_kl", "value_loss"):
                self.logger.record(f"train/{k}", metrics[k])

        def _load_taskrl_weights(self) -> None:
            state = self.taskrl_agent.state
            p, v = state.policy["params"], state.value["params"]["OrthoMLP_0"]
            m = p["OrthoMLP_0"]
            pi, vf = self.policy.mlp_extractor.policy_net, self.policy.mlp_extractor.value_net
            with torch.no_grad():
                for layer, tree in ((pi[0], m["Dense_0"]), (pi[2], m["Dense_1"]),
                                    (self.policy.action_net, m["Dense_2"]),
                                    (vf[0], v["Dense_0"]), (vf[2], v["Dense_1"]),
                                    (self.policy.value_net, v["Dense_2"])):
                    layer.weight.copy_(torch.from_numpy(np.asarray(tree["kernel"]).T.copy()))
                    layer.bias.copy_(torch.from_numpy(np.asarray(tree["bias"]).copy()))
                self.policy.log_std.copy_(torch.from_numpy(np.asarray(p["log_std"]).copy()))

    return TaskrlUpdatePPO


def check_train(preset: str, steps: int, epochs: int, seed: int) -> dict[str, dict[str, float]]:
    """:class:`TaskrlUpdatePPO`'s ``train()`` against SB3's own on the same rollout buffer.

    The hybrid collects ``steps`` steps and updates (``epochs`` epochs of one minibatch, so
    neither side's shuffle enters); a plain ``PPO`` with the hybrid's initial weights is handed
    that buffer (its own GAE from SB3's values) and trains. Returns, per SB3 parameter tensor,
    ``max_abs_change`` (SB3's update) and ``diff_over_change`` (max |hybrid − SB3| over it):
    float32 noise when the hybrid's rollout conversion (episode starts → ``dones``, the last
    observation) and weight copies are right.
    """
    import copy

    import torch
    from parity import sb3_constructor_kwargs, sb3_settings
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.logger import configure
    from stable_baselines3.common.vec_env import VecNormalize

    from taskrl.presets import get_preset

    settings, wrap, _ = sb3_settings("ppo", get_preset(preset))
    kw, pk = sb3_constructor_kwargs(settings)
    kw.update(n_steps=steps, batch_size=steps, n_epochs=epochs)

    def build(cls: type) -> Any:
        venv = VecNormalize(make_vec_env(get_preset(preset).env, n_envs=1, seed=seed),
                            norm_obs=True, norm_reward=False, clip_obs=wrap["obs_clip"])
        model = cls("MlpPolicy", venv, seed=seed, device="cpu", policy_kwargs=pk, verbose=0, **kw)
        model.set_logger(configure(None, []))
        return model

    hybrid = build(taskrl_update_ppo(preset, n_epochs=epochs, minibatch_size=steps,
                                     rollout_length=steps))
    start = copy.deepcopy(hybrid.policy.state_dict())
    hybrid.learn(total_timesteps=steps)
    sb3 = build(PPO)
    sb3.policy.load_state_dict(start)
    ours, theirs = hybrid.rollout_buffer, sb3.rollout_buffer
    for key in ("observations", "actions", "rewards", "episode_starts", "values", "log_probs"):
        getattr(theirs, key)[:] = getattr(ours, key)
    theirs.full = True
    with torch.no_grad():
        last = sb3.policy.predict_values(torch.as_tensor(hybrid._last_obs))
    theirs.compute_returns_and_advantage(last_values=last, dones=hybrid._last_episode_starts)
    sb3._current_progress_remaining = 1.0
    sb3.train()
    a, b = dict(hybrid.policy.named_parameters()), dict(sb3.policy.named_parameters())
    out = {}
    for name, ours_p in a.items():
        change = float((b[name] - start[name]).abs().max())
        diff = float((ours_p - b[name]).abs().max())
        out[name] = {"max_abs_change": change, "diff_over_change": diff / change}
    return out


def reverse_worker(spec: dict[str, Any]) -> int:
    """One ``taskrl-collect+sb3-update`` run in this process (module docstring): eval rows in
    ``metrics.jsonl`` at step 0 and after the first train loop past each ``eval_every``."""
    import jax.numpy as jnp
    import torch
    from parity import sb3_constructor_kwargs, taskrl_config, taskrl_overrides
    from ppo_update_vs_sb3 import _copy_weights, fill_sb3_buffer
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.logger import configure

    from taskrl.nets.normalizer import update_obs_norm
    from taskrl.rollout.episodes import EVAL_SEED
    from taskrl.trainers.ppo import PPOTrainer

    torch.set_num_threads(spec["torch_threads"])
    steps, every = spec["steps"], spec["eval_every"]
    cfg = taskrl_config(spec["preset"], [f"seed={spec['seed']}", *taskrl_overrides(
        spec["preset"], steps, steps // every, spec["eval_episodes"])])
    trainer = PPOTrainer(cfg)
    kw, pk = sb3_constructor_kwargs(spec["kwargs"])
    model = PPO("MlpPolicy", make_vec_env(cfg.env, n_envs=1, seed=spec["seed"]),
                seed=spec["seed"], device="cpu", policy_kwargs=pk, verbose=0, **kw)
    model.set_logger(configure(None, []))
    agent = trainer.agent
    pol, val = _copy_weights(model.policy)
    agent.state = agent.state._replace(policy=pol, value=val)

    def sb3_update(rollout: dict[str, np.ndarray]) -> dict[str, float]:
        norm = agent.state.obs_norm
        normed = dict(rollout)
        for key in ("obs", "final_obs", "last_obs"):
            normed[key] = np.asarray(agent._norm(norm, jnp.asarray(rollout[key])))
        fill_sb3_buffer(model, normed)
        model._current_progress_remaining = 1.0
        model.train()
        p, v = _copy_weights(model.policy)
        agent.state = agent.state._replace(policy=p, value=v,
                                           obs_norm=update_obs_norm(norm, rollout["obs"]))
        return {}

    agent.update = sb3_update  # type: ignore[method-assign]
    metrics, t0 = Path(spec["run_dir"]) / "metrics.jsonl", time.time()

    def evaluate() -> None:
        returns = trainer.evaluate_on(trainer.eval_env, spec["eval_episodes"], EVAL_SEED)
        row = {"env_steps": trainer.env_steps, "eval_return": float(np.mean(returns)),
               "eval_returns": returns, "wall_s": round(time.time() - t0, 2)}
        with open(metrics, "a") as f:
            f.write(json.dumps(row) + "\n")

    evaluate()
    while trainer.env_steps < steps:
        before = trainer.env_steps
        trainer.train_loop()
        if trainer.env_steps // every > before // every or trainer.env_steps >= steps:
            evaluate()
    trainer.close()
    return 0


def worker(spec_path: str) -> int:
    """One run (a child process), through :func:`parity.sb3_worker`."""
    from parity import sb3_worker

    spec = json.loads(Path(spec_path).read_text())
    if spec["arm"] == REVERSE:
        return reverse_worker(spec)
    classes = {"ppo": taskrl_update_ppo(spec["preset"])} if spec["arm"] == HYBRID else None
    return sb3_worker(Path(spec_path), classes)


def taskrl_finals(preset: str, steps: int) -> dict[int, float]:
    """taskrl's own final eval returns per seed at ``steps``, from the parity results files."""
    out: dict[int, float] = {}
    for name in ("parity", "parity_hopper_seeds23"):
        path = RESULTS_DIR / f"{name}.json"
        if not path.exists():
            continue
        for pair in json.loads(path.read_text())["pairs"].values():
            if pair.get("learner") != f"taskrl {preset}" or pair.get("env_steps") != steps:
                continue
            for run in pair["runs"]:
                out.setdefault(int(run["seed"]), float(run["final_eval_return"]))
    return out


def summary(run_dir: Path, seed: int) -> dict[str, Any]:
    """Final and per-checkpoint eval returns of one run (its ``metrics.jsonl``)."""
    from taskrl.run import read_metrics

    rows = [r for r in read_metrics(run_dir) if r.get("eval_return") is not None]
    after_start = [r["eval_return"] for r in rows if r["env_steps"] > 0]
    return {"seed": seed, "run_dir": str(run_dir), "wall_clock_s": rows[-1].get("wall_s"),
            "final_env_steps": rows[-1]["env_steps"], "final_eval_return": rows[-1]["eval_return"],
            "mean_over_checkpoints": statistics.fmean(after_start),
            "checkpoints": [{"env_steps": r["env_steps"], "eval_return": r["eval_return"]}
                            for r in rows]}


LATE = 5
"""Evaluations at the end of a run averaged into its "late mean" (300k–500k of a 500k run)."""


def pooled_runs(results_dir: Path, preset: str, steps: int) -> dict[str, list[dict[str, Any]]]:
    """Every run of each arm on record, from this script's results files (``ppo_hybrid*.json``)
    and the parity files (their taskrl runs under ``taskrl``, their SB3 runs under ``sb3``).

    A run appears once: taskrl's repeat bit for bit per seed, and an SB3 run recorded twice
    (same seed and torch thread count) has the same checkpoints, so runs are keyed by
    (arm, seed, checkpoint returns)."""
    runs: dict[tuple[str, int, tuple[float, ...]], dict[str, Any]] = {}

    def add(arm: str, run: dict[str, Any], source: str) -> None:
        curve = tuple(round(c["eval_return"], 3) for c in run["checkpoints"])
        key = (arm, int(run["seed"]), curve if arm != TASKRL else ())
        runs.setdefault(key, {"arm": arm, "seed": int(run["seed"]), "source": source,
                              "returns": [c["eval_return"] for c in run["checkpoints"]]})

    for path in sorted(results_dir.glob("ppo_hybrid*.json")):
        if path.stem == POOLED:
            continue
        res = json.loads(path.read_text())
        if res.get("preset") != preset or res.get("steps") != steps or "arms" not in res:
            continue
        for arm, a in res["arms"].items():
            for run in a["runs"]:
                add(arm, run, path.name)
    for name in ("parity", "parity_hopper_seeds23"):
        path = results_dir / f"{name}.json"
        if not path.exists():
            continue
        pair = json.loads(path.read_text())["pairs"].get(preset)
        if pair is None or pair.get("env_steps") != steps:
            continue
        for arm, key in ((TASKRL, "runs"), (SB3, "peer_runs")):
            for run in pair[key]:
                add(arm, run, path.name)
    out: dict[str, list[dict[str, Any]]] = {}
    for (arm, _, _), run in sorted(runs.items(), key=lambda kv: (kv[0][0], kv[0][1])):
        out.setdefault(arm, []).append(run)
    return out


def pool(results_dir: Path, preset: str, steps: int) -> dict[str, Any]:
    """Per arm over :func:`pooled_runs`: finals and late means with their mean and 95 %
    bootstrap CI; Welch's t-test of each arm against ``taskrl``."""
    from scipy import stats

    from taskrl.report.stats import mean_ci

    runs = pooled_runs(results_dir, preset, steps)
    arms: dict[str, Any] = {}
    for arm, rs in runs.items():
        finals = [r["returns"][-1] for r in rs]
        late = [float(np.mean(r["returns"][-LATE:])) for r in rs]
        arms[arm] = {"n": len(rs), "seeds": [r["seed"] for r in rs],
                     "sources": sorted({r["source"] for r in rs}), "finals": finals,
                     "late_means": late,
                     "final_mean": float(np.mean(finals)), "final_ci95": list(mean_ci(finals)[1:]),
                     "late_mean": float(np.mean(late)), "late_ci95": list(mean_ci(late)[1:]),
                     "runs_below_1000_at_every_late_eval": sum(
                         max(r["returns"][-LATE:]) < 1000 for r in rs)}
    if TASKRL in arms:
        for arm, a in arms.items():
            if arm != TASKRL and a["n"] > 1:
                for metric in ("finals", "late_means"):
                    t = stats.ttest_ind(a[metric], arms[TASKRL][metric], equal_var=False)
                    a[f"welch_p_vs_taskrl_{metric}"] = float(t.pvalue)
    return {"preset": preset, "steps": steps, "late_evaluations": LATE, "arms": arms}


def pool_markdown(res: dict[str, Any]) -> str:
    lines = [(f"`{res['preset']}`, {res['steps']} env steps: every run on record per arm "
              f"(`ppo_hybrid*.json`, `parity*.json`). Late mean = mean of a run's last "
              f"{res['late_evaluations']} evaluations; [95 % bootstrap CI]; p = Welch's t-test "
              "against the taskrl arm."), "",
             ("| arm | runs | final mean [CI] | p | late mean [CI] | p | stuck (< 1000 at "
              "every late eval) |"), "|---|---|---|---|---|---|---|"]
    for arm, a in res["arms"].items():
        fp = a.get("welch_p_vs_taskrl_finals")
        lp = a.get("welch_p_vs_taskrl_late_means")
        lines.append(
            f"| {arm} | {a['n']} | {a['final_mean']:.0f} [{a['final_ci95'][0]:.0f}, "
            f"{a['final_ci95'][1]:.0f}] | {'' if fp is None else f'{fp:.3f}'} | "
            f"{a['late_mean']:.0f} [{a['late_ci95'][0]:.0f}, {a['late_ci95'][1]:.0f}] | "
            f"{'' if lp is None else f'{lp:.3f}'} | {a['runs_below_1000_at_every_late_eval']} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--worker", help=argparse.SUPPRESS)
    p.add_argument("--preset", default="ppo-hopper")
    p.add_argument("--seeds", type=int, default=4)
    p.add_argument("--first-seed", type=int, default=0)
    p.add_argument("--steps", type=int, default=500_000)
    p.add_argument("--evals", type=int, default=10)
    p.add_argument("--eval-episodes", type=int, default=5)
    p.add_argument("--arms", default=f"{HYBRID},{SB3}")
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("--root", default="/tmp/ppo_hybrid")
    p.add_argument("--name", default="ppo_hybrid")
    p.add_argument("--out-dir", type=Path, default=RESULTS_DIR)
    p.add_argument("--pool", action="store_true",
                   help="train nothing: pool every recorded run per arm -> ppo_hybrid_pooled")
    args = p.parse_args(argv)
    if args.worker:
        return worker(args.worker)
    if args.pool:
        res = pool(args.out_dir, args.preset, args.steps)
        write_results(POOLED, res, pool_markdown(res), out_dir=args.out_dir)
        print(pool_markdown(res))
        return 0

    from _runs import Trial, run_queue, train_command
    from parity import sb3_settings, taskrl_overrides

    from taskrl.presets import get_preset

    cfg = get_preset(args.preset)
    kw, wrap, notes = sb3_settings("ppo", cfg)
    arms = args.arms.split(",")
    seeds = list(range(args.first_seed, args.first_seed + args.seeds))
    threads = max(1, (os.cpu_count() or 2) // max(1, args.jobs))
    runs: dict[tuple[str, int], Path] = {}
    trials = []
    for seed in seeds:
        for arm in arms:
            run_dir = Path(args.root) / arm / f"steps{args.steps}" / f"seed{seed}"
            runs[arm, seed] = run_dir
            if (run_dir / "done").exists():
                continue
            if arm == TASKRL:
                if run_dir.exists():
                    shutil.rmtree(run_dir)
                trials.append(train_command(args.preset, seed, taskrl_overrides(
                    args.preset, args.steps, args.evals, args.eval_episodes), run_dir))
                continue
            run_dir.mkdir(parents=True, exist_ok=True)
            (run_dir / "metrics.jsonl").unlink(missing_ok=True)
            sp = {"arm": arm, "preset": args.preset, "algo": "ppo", "env": cfg.env,
                  "seed": seed, "steps": args.steps, "eval_every": max(1, args.steps // args.evals),
                  "eval_episodes": args.eval_episodes, "run_dir": str(run_dir),
                  "torch_threads": threads, "kwargs": kw, "wrap": wrap}
            (run_dir / "peer.json").write_text(json.dumps(sp, indent=2))
            trials.append(Trial(run_dir, command=(
                sys.executable, str(Path(__file__).resolve()), "--worker",
                str(run_dir / "peer.json")), log=run_dir / "log.txt", name=f"{arm}/seed{seed}"))
    t0 = time.time()
    run_queue(trials, args.jobs)
    for run_dir in runs.values():
        (run_dir / "done").touch()
    per_arm: dict[str, Any] = {}
    for arm in arms:
        summaries = [summary(runs[arm, s], s) for s in seeds]
        finals = [s["final_eval_return"] for s in summaries]
        per_arm[arm] = {"runs": summaries, "finals": finals,
                        "final_mean": statistics.fmean(finals),
                        "final_std": statistics.pstdev(finals),
                        "mean_over_checkpoints": statistics.fmean(
                            s["mean_over_checkpoints"] for s in summaries)}
    own = taskrl_finals(args.preset, args.steps)
    res = {"preset": args.preset, "env": cfg.env, "steps": args.steps, "seeds": seeds,
           "jobs": args.jobs, "torch_threads_per_run": threads, "sb3_kwargs": kw,
           "sb3_wrap": wrap, "notes": notes, "arms": per_arm,
           "taskrl_finals_from_parity_files": {str(k): v for k, v in sorted(own.items())},
           "wall_clock_s_of_this_invocation": round(time.time() - t0, 1)}
    write_results(args.name, res, markdown(res), out_dir=args.out_dir)
    print(markdown(res))
    return 0


def markdown(res: dict[str, Any]) -> str:
    lines = [(f"{res['env']}, {res['steps']} env steps, `{res['preset']}` settings on SB3's "
              f"PPO (`parity.sb3_settings`), seeds {res['seeds']}, {res['jobs']} runs at a time."),
             "", "| arm | finals | final mean ± std | mean over checkpoints |",
             "|---|---|---|---|"]
    for arm, a in res["arms"].items():
        lines.append(f"| {arm} | {', '.join(f'{x:.0f}' for x in a['finals'])} | "
                     f"{a['final_mean']:.0f} ± {a['final_std']:.0f} | "
                     f"{a['mean_over_checkpoints']:.0f} |")
    own = res["taskrl_finals_from_parity_files"]
    if own:
        vals = list(own.values())
        lines.append(f"| taskrl `{res['preset']}` (parity files, seeds {', '.join(own)}) | "
                     f"{', '.join(f'{x:.0f}' for x in vals)} | "
                     f"{statistics.fmean(vals):.0f} ± {statistics.pstdev(vals):.0f} | |")
    return "\n".join(lines)


if __name__ == "__main__":
    raise SystemExit(main())
