"""Thesis 003's central claim at this machine's scale: Meta-World ML1 with demonstrations, with
language instructions, and with rewards only (Fig 5.3's arms), the same learner and core.

Every arm (``--modes``) trains ``--seeds`` seeds of ``ml1-<--task>-<mode>[<--suffix>]`` for
``--steps`` env steps (agent steps) as ordinary run dirs ``ROOT/<mode>/seedK`` on the local sweep
backend (finished runs reused, unfinished ones resumed, runs made with the same settings for a
smaller ``--steps`` trained on to it); ``--extra key=value`` applies to every
run (the learner settings all arms share). Each evaluation (``eval_every``) plays the fixed
evaluation set on the train goals and on the *test* goals (ML1's 50 goals that training never
sees) with the stochastic policy, 3 trials per episode. Per arm:

- ``test_success``: the average trial success on the test goals at every evaluation, mean over
  seeds with a 95 % percentile-bootstrap band (:func:`taskrl.report.stats.mean_band`);
- ``final_test_success``: the last evaluation's, per seed, mean and interval; the same for the
  train goals; ``final_test_success_per_trial``: the last test evaluation by trial index (trial
  0 follows the instruction phase, a later one follows one only after a failed trial);

and ``success_ratio_demo_vs_rewards`` / ``success_ratio_language_vs_rewards``: the final mean test
success of the arm over rewards-only's (denominator floored at 0.01), and the same at every
shared evaluation under ``success_ratio_<mode>_vs_rewards_by_eval``. The thesis' claim holds
here if demonstrations reach ≥ 2× rewards-only and language ≥ 1×. ``--modes`` may add
``goal-visible`` (``ml1-<task>-goal-visible``: rewards only with the goal in every trial's
observation), the bound on what an instruction can add at the budget. ``goal_probe`` per arm
(``--probe-episodes``): the held-out R² of the hidden goal decoded from each seed's core features
at every trial start (:mod:`taskrl.analysis.goal_probe`), beside an untrained network's;
``goal_paths`` per arm (``--paths-episodes``): each trial's TCP path scored against its own goal
and against the other episodes' goals with the sampled actions the evaluation plays
(:mod:`taskrl.analysis.goal_paths`; ``hit_own ≈ hit_other``: the successes come from covering
the goal region, not from knowing the goal), mean over seeds per trial; and
``wall_clock_s_per_million_env_steps``, the mean wall clock of the runs this invocation trained
per million env steps (``--jobs`` at a time, start-up and compilation included, so short runs
overstate it) beside ``steady_s_per_million_env_steps``: the time between a run's last two
checkpoints over the env steps between them (training plus one evaluation and one checkpoint per
``eval_every``: what each further million costs), mean over the runs that have two. Writes
``benchmarks/results/<--name>.{json,md}``.

    python benchmarks/ml1_instructions.py --task reach --steps 3000000 --seeds 3 --jobs 2
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from _results import RESULTS_DIR, Recorder, md_table
from _runs import check_same_settings, needs_steps, resume_command, run_queue, train_command

from taskrl.report.stats import mean_band, mean_ci
from taskrl.run import read_metrics

RATIO_FLOOR = 0.01
TEST_KEY, TRAIN_KEY = "eval/test/success", "eval/train/success"
TEST_RETURN_KEY = "eval/test/return"
"""The test-goal episode return (dense reward summed over the trials): it moves before success
does, so it says whether a run that does not succeed yet is learning."""


def eval_curve(run_dir: Path, key: str) -> tuple[list[int], list[float]]:
    rows = [r for r in read_metrics(run_dir) if key in r]
    return [int(r["env_steps"]) for r in rows], [float(r[key]) for r in rows]


def summarise_arm(run_dirs: list[Path]) -> dict[str, Any]:
    curves = [eval_curve(d, TEST_KEY) for d in run_dirs]
    steps = sorted(set.intersection(*(set(s) for s, _ in curves))) if curves else []
    ys = np.array([[dict(zip(s, v, strict=True))[t] for t in steps] for s, v in curves])
    mean, low, high = mean_band(ys) if len(ys) else (np.array([]),) * 3
    out: dict[str, Any] = {"seeds": len(run_dirs), "curve_steps": steps,
                           "test_success_mean": mean.tolist(), "test_success_ci95_low": low.tolist(),
                           "test_success_ci95_high": high.tolist()}
    for name, key in (("final_test_success", TEST_KEY), ("final_train_success", TRAIN_KEY)):
        finals = [eval_curve(d, key)[1][-1] for d in run_dirs]
        m, lo, hi = mean_ci(finals)
        out[name] = {"mean": m, "ci95": [lo, hi], "per_seed": finals}
    out["final_test_success_per_trial"] = final_per_trial(run_dirs)
    returns = [dict(zip(*eval_curve(d, TEST_RETURN_KEY), strict=True)) for d in run_dirs]
    if steps and all(all(t in r for t in steps) for r in returns):
        per_seed = [[r[t] for t in steps] for r in returns]
        out["test_return_per_seed"] = per_seed
        out["test_return_mean"] = np.mean(per_seed, axis=0).tolist()
    return out


def final_per_trial(run_dirs: list[Path]) -> dict[str, Any]:
    """Each seed's last test evaluation split by trial index (``eval/test/success/trial_<i>``):
    per seed, and the mean over seeds per trial. Trial 0 follows the instruction phase; a
    later trial follows one only after a failure (thesis 003 §4.2), so the split shows whether
    an arm's success comes from the instruction or from the trials' own feedback."""
    per_seed = []
    for d in run_dirs:
        rows = [r for r in read_metrics(d) if TEST_KEY in r]
        last = rows[-1] if rows else {}
        n = sum(1 for k in last if k.startswith(f"{TEST_KEY}/trial_"))
        per_seed.append([float(last[f"{TEST_KEY}/trial_{i}"]) for i in range(n)])
    n = min((len(s) for s in per_seed), default=0)
    return {"per_seed": per_seed,
            "mean": [float(np.mean([s[i] for s in per_seed])) for i in range(n)]}


def probe_arm(run_dirs: list[Path], episodes: int) -> dict[str, Any]:
    """The goal probe (:mod:`taskrl.analysis.goal_probe`) of each seed's final checkpoint on
    the test goals; per trial start the mean over seeds of the held-out R² (trained network,
    untrained network, shuffled goals) and the per-seed values."""
    from taskrl.analysis.goal_probe import probe_run

    per_seed = [probe_run(d, "test", episodes)["trials"] for d in run_dirs]
    out: dict[str, Any] = {"episodes": episodes, "per_seed": per_seed}
    for key in ("r2", "r2_untrained", "r2_shuffled_goals"):
        out[f"{key}_mean"] = [float(np.mean([s[k][key] for s in per_seed]))
                              for k in range(len(per_seed[0]))]
    return out


def paths_arm(run_dirs: list[Path], episodes: int, split: str = "test",
              deterministic: bool = False) -> dict[str, Any]:
    """The path analysis (:mod:`taskrl.analysis.goal_paths`) of each seed's final checkpoint on
    ``split``'s goals, with the evaluation's sampled actions unless ``deterministic``: per
    trial the mean over seeds of every score, and the per-seed rows."""
    from taskrl.analysis.goal_paths import paths_run

    per_seed = [paths_run(d, split, episodes, deterministic=deterministic)["trials"]
                for d in run_dirs]
    n = min(len(s) for s in per_seed)
    keys = [k for k in per_seed[0][0] if k != "trial"]
    return {"seeds": len(run_dirs), "episodes": episodes, "per_seed": per_seed,
            "mean": [{k: float(np.mean([s[t][k] for s in per_seed])) for k in keys}
                     for t in range(n)]}


def steady_seconds_per_million(run_dir: Path) -> float | None:
    """Seconds per million env steps between the run's last two checkpoints (their file
    times; the steps from their names), or None with fewer than two."""
    from taskrl.checkpoint import checkpoint_env_steps, list_checkpoints

    ckpts = list_checkpoints(run_dir / "checkpoints")[-2:]
    if len(ckpts) < 2:
        return None
    a, b = (checkpoint_env_steps(c) for c in ckpts)
    ta, tb = (c.stat().st_mtime for c in ckpts)
    return (tb - ta) / (b - a) * 1e6 if b > a else None


def success_ratio(arm: float, rewards: float) -> float:
    """Final test success of an arm over rewards-only's, the denominator floored at 0.01."""
    return float(arm / max(rewards, RATIO_FLOOR))


def ratio_curve(arm: dict[str, Any], rewards: dict[str, Any]) -> dict[str, list]:
    """:func:`success_ratio` at every evaluation both arms share (issue 36: "at equal env
    steps"): ``{"env_steps": [...], "ratio": [...]}`` of the seed-mean test success."""
    base = dict(zip(rewards["curve_steps"], rewards["test_success_mean"], strict=True))
    pairs = [(t, success_ratio(m, base[t]))
             for t, m in zip(arm["curve_steps"], arm["test_success_mean"], strict=True)
             if t in base]
    return {"env_steps": [t for t, _ in pairs], "ratio": [r for _, r in pairs]}


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--task", default="reach", help="ML1 preset key: reach | push | pick-place")
    p.add_argument("--modes", default="demo,language,rewards")
    p.add_argument("--suffix", default="",
                   help="preset suffix, e.g. --suffix=-gru (with the =, as the value starts with -)")
    p.add_argument("--steps", type=int, default=3_000_000)
    p.add_argument("--eval-every", type=int, default=100_000)
    p.add_argument("--seeds", type=int, default=3)
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("--extra", action="append", default=[], metavar="key=value")
    p.add_argument("--probe-episodes", type=int, default=50,
                   help="test-goal episodes of the goal probe per run (0: no probe)")
    p.add_argument("--paths-episodes", type=int, default=30,
                   help="test-goal episodes of the path analysis per run (0: none)")
    p.add_argument("--root", default=None, help="run dirs (default runs/bench-<--name>)")
    p.add_argument("--name", default=None, help="results name (default ml1_instructions_<task>)")
    p.add_argument("--out-dir", default=None, help="results dir (default benchmarks/results)")
    args = p.parse_args(argv)
    name = args.name or f"ml1_instructions_{args.task}".replace("-", "_")
    rec = Recorder(name, Path(args.out_dir) if args.out_dir else RESULTS_DIR, argv)
    root = Path(args.root or f"runs/bench-{name}")
    modes = [m for m in args.modes.split(",") if m]
    overrides = [f"total_steps={args.steps}", f"eval_every={args.eval_every}",
                 f"checkpoint_every={args.eval_every}", *args.extra]
    todo, dirs = [], {}
    for s in range(args.seeds):  # seed-major: the arms of one seed run side by side
        for mode in modes:
            d = root / mode / f"seed{s}"
            dirs.setdefault(mode, []).append(d)
            if needs_steps(d, args.steps):  # unfinished, or made for a smaller --steps
                check_same_settings(d, overrides, "ml1_instructions", "--extra")
                todo.append(resume_command(d, total_steps=args.steps))
            elif not (d / "checkpoints").exists():
                todo.append(train_command(f"ml1-{args.task}-{mode}{args.suffix}", s, overrides, d))
    finished = run_queue(todo, args.jobs)
    arms = {mode: summarise_arm(dirs[mode]) for mode in modes}
    if args.probe_episodes:
        for mode in modes:
            arms[mode]["goal_probe"] = probe_arm(dirs[mode], args.probe_episodes)
    if args.paths_episodes:
        for mode in modes:
            arms[mode]["goal_paths"] = paths_arm(dirs[mode], args.paths_episodes)
    walls = [r.wall_s for r in finished if r.wall_s]
    steady = [x for runs in dirs.values() for d in runs if (x := steady_seconds_per_million(d))]
    res: dict[str, Any] = {"task": args.task, "suffix": args.suffix, "env_steps": args.steps,
                           "seeds": args.seeds, "eval_every": args.eval_every, "extra": args.extra,
                           "runs_trained_by_this_invocation": len(todo), "jobs": args.jobs,
                           "wall_clock_s_per_million_env_steps": (
                               float(np.mean(walls)) / args.steps * 1e6 if walls else None),
                           "steady_s_per_million_env_steps": (
                               float(np.mean(steady)) if steady else None),
                           "arms": arms}
    if "rewards" in arms:
        base = arms["rewards"]["final_test_success"]["mean"]
        for mode in ("demo", "language"):
            if mode in arms:
                res[f"success_ratio_{mode}_vs_rewards"] = success_ratio(
                    arms[mode]["final_test_success"]["mean"], base)
                res[f"success_ratio_{mode}_vs_rewards_by_eval"] = ratio_curve(
                    arms[mode], arms["rewards"])
    rows = []
    for mode, a in arms.items():
        t, tr = a["final_test_success"], a["final_train_success"]
        ratio = res.get(f"success_ratio_{mode}_vs_rewards")
        probe = a.get("goal_probe")
        r2 = "—" if probe is None else (f"{probe['r2_mean'][0]:.2f} (untrained "
                                        f"{probe['r2_untrained_mean'][0]:.2f})")
        by_trial = " / ".join(f"{x:.2f}" for x in a["final_test_success_per_trial"]["mean"])
        paths = a.get("goal_paths")
        hits = "—" if paths is None else (f"{paths['mean'][0]['hit_own']:.2f} / "
                                          f"{paths['mean'][0]['hit_other']:.2f}")
        rows.append([mode, a["seeds"], f"{t['mean']:.3f} [{t['ci95'][0]:.3f}, {t['ci95'][1]:.3f}]",
                     by_trial or "—", f"{tr['mean']:.3f}", "—" if ratio is None else f"{ratio:.2f}",
                     r2, hits])
    lines = [(f"ML1 {args.task}{args.suffix}, {args.steps} env steps, {args.seeds} seeds; average "
             "trial success of the stochastic policy at the last evaluation (95 % bootstrap "
             "interval over seeds)."), "",
             md_table(["arm", "seeds", "test-goal success", "test-goal success by trial",
                       "train-goal success",
                       "ratio vs rewards-only", "goal R² at trial 0",
                       "trial 0 path hits own / other goals"], rows)]
    wall, steady = (res["wall_clock_s_per_million_env_steps"],
                    res["steady_s_per_million_env_steps"])
    if wall is not None or steady is not None:
        parts = [] if wall is None else [
            (f"{wall / 60:.0f} min per run, {args.jobs} runs at a time on this machine, "
             "start-up included")]
        if steady is not None:
            parts.append(f"{steady / 60:.0f} min per further million (last two checkpoints, "
                         f"an evaluation every {args.eval_every})")
        lines += ["", f"Wall clock per million env steps: {'; '.join(parts)}."]
    rec.write(res, lines)
    print("\n".join(lines))


if __name__ == "__main__":
    main()
