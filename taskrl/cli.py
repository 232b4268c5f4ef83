"""``taskrl`` command line: list, train, resume, eval, sweep, report, transfer, skills, check,
fidelity, value-error, probe, paths."""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import sys
from pathlib import Path
from typing import Any

from taskrl.errors import TaskRLError

LIST_KINDS = ("presets", "task-families", "relabelers", "agents", "sweep-backends")


def _cmd_list(args: argparse.Namespace) -> int:
    """``taskrl list`` prints the presets; ``taskrl list KIND`` one registry (``all``: every
    kind, a header each). Entries show their declared traits."""
    from taskrl.presets import PRESETS
    from taskrl.registry import KINDS

    kinds = LIST_KINDS if args.kind == "all" else (args.kind,)
    for n, kind in enumerate(kinds):
        if len(kinds) > 1:
            print(("\n" if n else "") + f"# {kind}")
        if kind == "presets":
            rows = [(name, desc) for name, (_, desc) in PRESETS.items()]
        else:
            entries = KINDS[kind.replace("-", " ")].entries()
            rows = []
            for e in entries:
                traits = [k for k, v in e.traits.items() if v is True]
                rows.append((e.name, e.description + (f"  [{', '.join(traits)}]" if traits
                                                      else "")))
        width = max(len(name) for name, _ in rows)
        for name, desc in rows:
            print(f"{name:<{width}}  {desc}")
    return 0


def _announce(result) -> None:
    import importlib.util

    print(f"run dir:      {result.run_dir}")
    board = f"tensorboard --logdir {result.run_dir / 'tb'}"
    if importlib.util.find_spec("tensorboard") is None:  # not a dependency of taskrl itself
        board += "   (TensorBoard is not installed: pip install tensorboard)"
    print(f"tensorboard:  {board}")
    if result.curve_png is not None:
        print(f"curve:        {result.curve_png}")
    if result.final_eval_return is not None:
        print(f"final eval return: {result.final_eval_return:.3f} at {result.env_steps} env steps")


def _cmd_train(args: argparse.Namespace) -> int:
    from taskrl.config import apply_overrides
    from taskrl.presets import get_preset
    from taskrl.run import Run

    config = apply_overrides(get_preset(args.preset), args.overrides)
    run = Run.create(config, Path(args.run_dir) if args.run_dir else None)
    print(f"training {config.preset} in {run.run_dir}", file=sys.stderr)
    _announce(run.train(progress=not args.no_progress, wandb_project=args.wandb))
    return 0


def _cmd_show(args: argparse.Namespace) -> int:
    """``taskrl show PRESET [key=value ...]``: the resolved, validated config as YAML (what
    ``train`` would write to config.yaml), without training."""
    import yaml

    from taskrl.config import apply_overrides
    from taskrl.presets import get_preset

    config = apply_overrides(get_preset(args.preset), args.overrides)
    print(yaml.safe_dump(config.to_dict(), sort_keys=False), end="")
    return 0


def _print_notes(run) -> None:
    """What opening a run dir found (damaged checkpoints skipped, torn log lines dropped)."""
    for note in run.notes:
        print(f"taskrl: {note}", file=sys.stderr)


def _cmd_resume(args: argparse.Namespace) -> int:
    from taskrl.run import Run

    total_steps = None
    for item in args.overrides:
        key, _, raw = item.partition("=")
        if key != "total_steps" or not raw.strip().isdigit():
            raise TaskRLError(f"resume takes only total_steps=N (a new budget), not {item!r}: "
                              "the other settings are the run's; start a new run to change them")
        total_steps = int(raw)
    run = Run.resume(Path(args.run_dir), total_steps=total_steps)
    _print_notes(run)
    print(f"resuming {run.run_dir} at env step {run.trainer.env_steps}", file=sys.stderr)
    _announce(run.train(progress=not args.no_progress, wandb_project=args.wandb))
    return 0


def _cmd_eval(args: argparse.Namespace) -> int:
    """Read-only (:meth:`taskrl.run.Run.open`): nothing in the run directory changes; the one
    file written is ``taskrl-results/<run>-<hash>/final.json`` (or ``--out``), replaced only
    with ``--force``."""
    import numpy as np

    from taskrl.outputs import default_out, refuse_overwrite
    from taskrl.run import Run

    if args.video:
        return _eval_video(args)
    path = Path(args.out) if args.out else default_out([args.run_dir]) / "final.json"
    refuse_overwrite([path], args.force, "taskrl eval")
    run = Run.open(Path(args.run_dir), eval_deterministic=args.deterministic)
    _print_notes(run)
    try:
        result = run.trainer.evaluate()
    finally:
        run.close()
    returns = np.asarray(result["eval_returns"])
    out = {"env_steps": run.trainer.env_steps, "eval_return": float(returns.mean()),
           "eval_return_std": float(returns.std()), "eval_returns": returns.tolist(),
           "checkpoint": str(run.checkpoint),
           "eval_deterministic": getattr(run.config, "eval_deterministic", None),
           "metrics": _json_metrics(result)}
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(out, indent=2))
    except OSError as exc:
        raise TaskRLError(f"cannot write {path}: {exc.strerror or exc}; pass another --out"
                          ) from None
    print(f"eval return {out['eval_return']:.3f} ± {out['eval_return_std']:.3f} over "
          f"{len(returns)} evaluation episodes at {out['env_steps']} env steps -> {path}")
    for key in sorted(k for k in out["metrics"] if k.endswith("/success")):
        print(f"{key} {out['metrics'][key]:.3f}")
    return 0


def _json_metrics(result: dict[str, Any]) -> dict[str, Any]:
    """The evaluation's other metrics (Meta-World: ``train/success``, ``test/success``, per
    trial and per class, ...): every finite number or list of numbers, under its own name."""
    out: dict[str, Any] = {}
    for key, value in result.items():
        if key in ("eval_return", "eval_returns"):
            continue
        if isinstance(value, (bool, int, float)) and math.isfinite(float(value)):
            out[key] = value
        elif isinstance(value, (list, tuple)) and all(
                isinstance(v, (int, float)) and math.isfinite(float(v)) for v in value):
            out[key] = [float(v) for v in value]
    return out


def _eval_video(args: argparse.Namespace) -> int:
    """``taskrl eval RUN --video``: MP4s of the deterministic policy, read-only as eval."""
    from taskrl.api import load
    from taskrl.outputs import default_out, refuse_overwrite

    out = Path(args.out) if args.out else default_out([args.run_dir]) / "video"
    refuse_overwrite([out], args.force, "taskrl eval --video")
    if args.video_episodes < 1:
        raise TaskRLError(f"--video-episodes must be at least 1, got {args.video_episodes}")
    with load(args.run_dir) as policy:
        _print_notes(policy._run)
        files = policy.record_video(out, episodes=args.video_episodes)
    for f in files:
        print(f"video: {f}")
    return 0


def _cmd_sweep(args: argparse.Namespace) -> int:
    from taskrl.sweeps.command import run_sweep

    return run_sweep(args)


def _cmd_check(args: argparse.Namespace) -> int:
    """``taskrl check [ENV ...]``: :mod:`taskrl.check` on the named envs (default: every
    registered task family); a failed check is a one-line error and exit status 2."""
    from taskrl.check import run_checks

    if args.steps < 1 or args.seed < 0:
        raise TaskRLError(f"need --steps >= 1 and --seed >= 0, got {args.steps} and {args.seed}")
    results = run_checks(args.envs or None, steps=args.steps, seed=args.seed)
    failed = [f"{r.env} {r.check}" for r in results if r.status == "FAIL"]
    if failed:
        raise TaskRLError(f"{len(failed)} check(s) failed: {', '.join(failed)}")
    print(f"all {sum(r.status == 'ok' for r in results)} applicable checks passed")
    return 0


def _cmd_report(args: argparse.Namespace) -> int:
    from taskrl.outputs import default_out
    from taskrl.report import write_report

    out = Path(args.out) if args.out else default_out(args.run_dirs, "report")
    if args.with_files and not args.html:
        raise TaskRLError("--with only applies to --html pages; add --html")
    if args.html:
        from taskrl.report.html import write_html_reports

        for page in write_html_reports([Path(p) for p in args.run_dirs], out,
                                       [Path(p) for p in args.with_files or ()],
                                       force=args.force):
            print(f"page: {page}")
        return 0
    pngs, md = write_report([Path(p) for p in args.run_dirs], out, force=args.force)
    print(md.read_text(), end="")
    for p in pngs:
        print(f"figure: {p}")
    print(f"table:  {md}")
    return 0


def _cmd_transfer(args: argparse.Namespace) -> int:
    from taskrl.analysis.transfer import DEFAULT_SEED, write_transfer
    from taskrl.outputs import default_out

    seed = DEFAULT_SEED if args.seed is None else args.seed
    result = write_transfer(args.run_dirs, args.perturb, episodes=args.episodes, seed=seed,
                            out=args.out or default_out(args.run_dirs), force=args.force)
    print(result.markdown, end="")
    print(f"table: {result.md_path}\ndata:  {result.json_path}")
    return 0


def _cmd_skills(args: argparse.Namespace) -> int:
    from taskrl.analysis.skill_report import write_skill_report
    from taskrl.outputs import default_out

    result = write_skill_report(args.run_dirs, out=args.out or default_out(args.run_dirs),
                                force=args.force)
    print(result.markdown, end="")
    print(f"table: {result.md_path}\ndata:  {result.json_path}")
    return 0


def _cmd_fidelity(args: argparse.Namespace) -> int:
    """``taskrl fidelity RUN_DIR``: relabeling fidelity of a hindsight run (thesis 001 Fig 3.7,
    :mod:`taskrl.analysis.fidelity`); writes ``taskrl-results/<run>/fidelity.{json,md,png}``
    (or ``--out``), never into the run dir."""
    from taskrl.analysis.fidelity import DEFAULT_SEED, write_fidelity
    from taskrl.outputs import default_out

    strategies = tuple(s for s in args.strategies.split(",") if s)
    result = write_fidelity(args.run_dir, args.out or default_out([args.run_dir]),
                            n_tasks=args.tasks, k=args.candidates, n_cache=args.cache,
                            strategies=strategies, deterministic=not args.stochastic,
                            seed=DEFAULT_SEED if args.seed is None else args.seed,
                            force=args.force)
    print(result.markdown, end="")
    print(f"figure: {result.png_path}\ntable:  {result.md_path}\ndata:   {result.json_path}")
    return 0


def _cmd_value_error(args: argparse.Namespace) -> int:
    """``taskrl value-error RUN_DIR``: the critic's error V̂ − V_MC on the tasks each
    relabeler chooses (:mod:`taskrl.analysis.value_error`); writes
    ``taskrl-results/<run>/value_error.{json,md}`` (or ``--out``), never into the run dir."""
    from taskrl.analysis.fidelity import DEFAULT_SEED
    from taskrl.analysis.value_error import write_value_error
    from taskrl.outputs import default_out

    strategies = tuple(s for s in args.strategies.split(",") if s)
    result = write_value_error(args.run_dir, args.out or default_out([args.run_dir]),
                               n_tasks=args.tasks, k=args.candidates, n_rollouts=args.rollouts,
                               strategies=strategies,
                               seed=DEFAULT_SEED if args.seed is None else args.seed,
                               force=args.force)
    print(result.markdown, end="")
    print(f"table: {result.md_path}\ndata:  {result.json_path}")
    return 0


def _cmd_probe(args: argparse.Namespace) -> int:
    """``taskrl probe RUN_DIR``: does a V-MPO run's memory carry the hidden goal of its
    instruction episodes (:mod:`taskrl.analysis.goal_probe`)? Writes
    ``taskrl-results/<run>/goal_probe.{json,md}`` (or ``--out``), never into the run dir."""
    from taskrl.analysis.goal_probe import DEFAULT_SEED, write_goal_probe
    from taskrl.outputs import default_out

    result = write_goal_probe(args.run_dir, args.out or default_out([args.run_dir]),
                              split=args.split, episodes=args.episodes,
                              seed=DEFAULT_SEED if args.seed is None else args.seed,
                              force=args.force)
    print(result.markdown, end="")
    print(f"table: {result.md_path}\ndata:  {result.json_path}")
    return 0


def _cmd_paths(args: argparse.Namespace) -> int:
    """``taskrl paths RUN_DIR``: does a V-MPO run on instruction episodes head for the hidden
    goal or sweep (:mod:`taskrl.analysis.goal_paths`)? Writes
    ``taskrl-results/<run>/goal_paths.{json,md}`` (or ``--out``), never into the run dir."""
    from taskrl.analysis.goal_paths import DEFAULT_SEED, write_goal_paths
    from taskrl.outputs import default_out

    result = write_goal_paths(args.run_dir, args.out or default_out([args.run_dir]),
                              split=args.split, episodes=args.episodes,
                              seed=DEFAULT_SEED if args.seed is None else args.seed,
                              force=args.force, deterministic=args.deterministic)
    print(result.markdown, end="")
    print(f"table: {result.md_path}\ndata:  {result.json_path}")
    return 0


class _Parser(argparse.ArgumentParser):
    """argparse with one-line usage errors (``taskrl: error: ...``), exit status 2."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(2, f"taskrl: error: {self.prog}: {message} (see `{self.prog} --help`)\n")


def build_parser() -> argparse.ArgumentParser:
    from taskrl import __version__

    p = _Parser(prog="taskrl", description=__doc__,
                epilog="--debug (anywhere): show the traceback of an error")
    p.add_argument("--version", action="version", version=f"taskrl {__version__}")
    sub = p.add_subparsers(dest="command", required=True)
    ls = sub.add_parser("list", help="list presets, or one registry: task families, "
                        "relabelers, agents, sweep backends")
    ls.add_argument("kind", nargs="?", default="presets", choices=(*LIST_KINDS, "all"))
    ls.set_defaults(fn=_cmd_list)

    t = sub.add_parser("train", help="train a preset with key=value overrides")
    t.add_argument("preset", help="a preset name (`taskrl list`)")
    t.add_argument("overrides", nargs="*", metavar="key=value",
                   help="config fields to change, e.g. seed=3 total_steps=20000 lr=3e-4 "
                   "(a wrong key or type is an error naming the valid ones)")
    t.add_argument("--run-dir", default=None,
                   help="where the run goes (default runs/<preset>/seed<k>-<date>-<time>)")
    t.add_argument("--no-progress", action="store_true", help="no progress bar")
    t.add_argument("--wandb", default=None, metavar="PROJECT", help="also log to Weights & "
                   "Biases (pip install 'taskrl[wandb]'; WANDB_MODE=offline keeps it on disk; "
                   "default $TASKRL_WANDB_PROJECT, else off)")
    t.set_defaults(fn=_cmd_train)

    sh = sub.add_parser("show", help="print a preset's resolved config (with key=value "
                        "overrides) as YAML, without training")
    sh.add_argument("preset", help="a preset name (`taskrl list`)")
    sh.add_argument("overrides", nargs="*", metavar="key=value")
    sh.set_defaults(fn=_cmd_show)

    r = sub.add_parser("resume", help="resume a run from its latest checkpoint; total_steps=N "
                       "trains a run on to a new budget")
    r.add_argument("run_dir", help="a run directory (the one holding config.yaml)")
    r.add_argument("overrides", nargs="*", metavar="total_steps=N",
                   help="a new budget, at least the checkpoint's step (the only override)")
    r.add_argument("--no-progress", action="store_true", help="no progress bar")
    r.add_argument("--wandb", default=None, metavar="PROJECT",
                   help="also log to Weights & Biases (the same W&B run as the first part)")
    r.set_defaults(fn=_cmd_resume)

    e = sub.add_parser("eval", help="evaluate a run's latest checkpoint on the fixed eval tasks")
    e.add_argument("run_dir", help="a run directory")
    e.add_argument("--out", default=None,
                   help="result file (default taskrl-results/<run>-<hash>/final.json)")
    e.add_argument("--force", action="store_true",
                   help="replace outputs an earlier run of this command wrote")
    e.add_argument("--video", action="store_true", help="write MP4s of the deterministic policy "
                   "instead (gymnasium RecordVideo; pip install 'taskrl[video]') to "
                   "taskrl-results/<run>-<hash>/video/ or --out DIR")
    e.add_argument("--video-episodes", type=int, default=1, help="episodes to record (default 1)")
    policy = e.add_mutually_exclusive_group()
    policy.add_argument("--deterministic", dest="deterministic", action="store_const",
                        const=True, default=None, help="evaluate the policy mean instead of "
                        "what the run's config says (V-MPO on Meta-World samples by default)")
    policy.add_argument("--stochastic", dest="deterministic", action="store_const",
                        const=False, help="evaluate by sampling the policy")
    e.set_defaults(fn=_cmd_eval)

    s = sub.add_parser("sweep", help="a grid of config values x seeds, on a sweep backend "
                       "(local processes or a Ray cluster)")
    from taskrl.sweeps.command import add_sweep_arguments

    add_sweep_arguments(s)
    s.set_defaults(fn=_cmd_sweep)

    ck = sub.add_parser("check", help="conformance checks of task families (gymnasium env "
                        "checker, batched reward, seeding, spaces, set_task)")
    ck.add_argument("envs", nargs="*", metavar="ENV", help="env names (default: every task "
                    "family, `taskrl list task-families`)")
    ck.add_argument("--steps", type=int, default=64, help="random steps per check (default 64)")
    ck.add_argument("--seed", type=int, default=0)
    ck.set_defaults(fn=_cmd_check)

    rp = sub.add_parser("report", help="learning curves (mean ± std over seeds) and a table; "
                        "--html: one self-contained page per sweep (bootstrap CIs, IQM, thesis "
                        "layouts and numbers)")
    rp.add_argument("run_dirs", nargs="+", metavar="DIR",
                    help="sweep dirs, run dirs or folders of runs (--html: one page per DIR)")
    rp.add_argument("--out", default=None,
                    help="output dir (default taskrl-results/report/<first dir>-<hash>)")
    rp.add_argument("--force", action="store_true",
                   help="replace outputs an earlier run of this command wrote")
    rp.add_argument("--html", action="store_true",
                    help="write DIR-name.html per DIR instead of PNGs and report.md")
    rp.add_argument("--with", dest="with_files", action="append", metavar="PATH",
                    help="(--html) transfer.json / skill_diversity.json files, or folders "
                    "holding them, for the Table 2.1 / 2.2 columns (repeatable; each run's "
                    "eval/ and taskrl-results/<run>-<hash>/ are searched anyway)")
    rp.set_defaults(fn=_cmd_report)

    tr = sub.add_parser("transfer", help="returns on dynamics-perturbed envs (thesis 001 Table 2.1)")
    tr.add_argument("run_dirs", nargs="+", metavar="RUN_DIR")
    tr.add_argument("--episodes", type=int, default=25, help="rollouts per env (default 25)")
    tr.add_argument("--perturb", action="append", default=None, metavar="KIND=F[,KIND=F...]",
                    help="mass, damping, inertia, friction factors (default: the Table 2.1 set, "
                    "each x1.5, inertia x1.3 on Ant)")
    tr.add_argument("--seed", type=int, default=None, help="first reset seed (default 20000000)")
    tr.add_argument("--out", default=None,
                    help="output dir (default: taskrl-results/<first run>[+N]-<hash>)")
    tr.add_argument("--force", action="store_true",
                   help="replace outputs an earlier run of this command wrote")
    tr.set_defaults(fn=_cmd_transfer)

    sk = sub.add_parser("skills", help="skill diversity of HiPPO runs (thesis 001 Table 2.2)")
    sk.add_argument("run_dirs", nargs="+", metavar="RUN_DIR")
    sk.add_argument("--out", default=None,
                    help="output dir (default: taskrl-results/<first run>[+N]-<hash>)")
    sk.add_argument("--force", action="store_true",
                   help="replace outputs an earlier run of this command wrote")
    sk.set_defaults(fn=_cmd_skills)

    fi = _analysis_parser(sub, "fidelity", "relabeling fidelity of a hindsight run: chosen vs "
                          "generating task weights (thesis 001 Fig 3.7)", 1000, "rollouts measured",
                          "air,advantage,max_reward,random")
    fi.add_argument("--cache", type=int, default=10,
                    help="N prior trajectories AIR compares against (default 10)")
    fi.add_argument("--stochastic", action="store_true",
                    help="roll out the stochastic policy (default: deterministic)")
    fi.set_defaults(fn=_cmd_fidelity)

    ve = _analysis_parser(sub, "value-error", "the critic's error on the tasks each relabeler "
                          "chooses (V(s0, z) vs Monte-Carlo returns) in a hindsight run", 200,
                          "rollouts relabeled", "advantage,random")
    ve.add_argument("--rollouts", type=int, default=16,
                    help="Monte-Carlo episodes per chosen task (default 16)")
    ve.set_defaults(fn=_cmd_value_error)

    pr = _instruction_analysis_parser(
        sub, "probe", "decode the hidden goal from a V-MPO run's memory at each trial start "
        "(ML1 / ML10 / ML45 instruction episodes; thesis 003)", 50, "50: ML1's goals", 40_000_000)
    pr.set_defaults(fn=_cmd_probe)

    pa = _instruction_analysis_parser(
        sub, "paths", "score each trial's hand path against its own hidden goal and the other "
        "episodes' goals: heading for the goal, or sweeping? (ML1 / ML10 / ML45 instruction "
        "episodes; thesis 003)", 30, "30", 41_000_000)
    policy = pa.add_mutually_exclusive_group()
    policy.add_argument("--deterministic", action="store_true", default=None,
                        help="play the policy's mean (default: what the run's evaluation plays)")
    policy.add_argument("--stochastic", action="store_false", dest="deterministic",
                        help="sample actions from the policy")
    pa.set_defaults(fn=_cmd_paths)
    return p


def _instruction_analysis_parser(sub: argparse._SubParsersAction, name: str, help: str,
                                 episodes: int, episodes_help: str, seed: int
                                 ) -> argparse.ArgumentParser:
    """The options ``taskrl probe`` and ``taskrl paths`` share: a V-MPO run on instruction
    episodes played on the fixed evaluation set of one split."""
    p = sub.add_parser(name, help=help)
    p.add_argument("run_dir")
    p.add_argument("--split", default="test", choices=("train", "test"),
                   help="whose goals the episodes play (default test)")
    p.add_argument("--episodes", type=int, default=episodes,
                   help=f"episodes of the fixed evaluation set (default {episodes_help})")
    p.add_argument("--seed", type=int, default=None, help=f"reset seed (default {seed})")
    p.add_argument("--out", default=None, help="output dir (default: taskrl-results/<run>-<hash>)")
    p.add_argument("--force", action="store_true",
                   help="replace outputs an earlier run of this command wrote")
    return p


def _analysis_parser(sub: argparse._SubParsersAction, name: str, help: str, tasks: int,
                     tasks_help: str, strategies: str) -> argparse.ArgumentParser:
    """A subcommand that analyses one hindsight run's relabeling: RUN_DIR, --tasks,
    --candidates, --strategies, --seed, --out (the arguments fidelity and value-error share)."""
    p = sub.add_parser(name, help=help)
    p.add_argument("run_dir")
    p.add_argument("--tasks", type=int, default=tasks, help=f"{tasks_help} (default {tasks})")
    p.add_argument("--candidates", type=int, default=100, help="K (default 100)")
    p.add_argument("--strategies", default=strategies,
                   help=f"comma-separated relabelers (default {strategies})")
    p.add_argument("--seed", type=int, default=None, help="task / reset seed (default 30000000)")
    p.add_argument("--out", default=None, help="output dir (default: taskrl-results/<run>-<hash>)")
    p.add_argument("--force", action="store_true",
                   help="replace outputs an earlier run of this command wrote")
    return p


_OVERRIDE = re.compile(r"^[A-Za-z_][A-Za-z0-9_.]*=")
"""A ``key=value`` override (not an option, not a path)."""


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return text or type(exc).__name__


def main(argv: list[str] | None = None) -> int:
    """Run one command. Every failure is one line on stderr and a non-zero exit: 2 for bad
    input or run state (:class:`TaskRLError`, usage errors), 1 for anything else (an internal
    error), 75 for a run or sweep stopped by SIGTERM / SIGINT / SIGUSR1 after its checkpoint
    (:mod:`taskrl.stop`), 130 on a second Ctrl-C; ``--debug`` anywhere (or ``TASKRL_DEBUG=1``) adds the traceback."""
    import traceback

    from taskrl.stop import EXIT_STOPPED, RunStopped

    argv = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in argv or os.environ.get("TASKRL_DEBUG", "") not in ("", "0")
    parser = build_parser()
    args, rest = parser.parse_known_args([a for a in argv if a != "--debug"])
    # key=value overrides may follow the options too (`taskrl sweep P --seeds 2 total_steps=N`)
    stray = [a for a in rest if not (_OVERRIDE.match(a) and hasattr(args, "overrides"))]
    if stray:
        parser.error(f"unrecognized arguments: {' '.join(stray)}")
    if rest:
        args.overrides = [*(args.overrides or []), *rest]
    try:
        return args.fn(args)
    except TaskRLError as exc:
        if debug:
            traceback.print_exc()
        print(f"taskrl: error: {_one_line(exc)}", file=sys.stderr)
        return 2
    except RunStopped as exc:  # a stop signal, honoured at a loop boundary (taskrl.stop)
        print(f"taskrl: {exc}", file=sys.stderr)
        return EXIT_STOPPED
    except KeyboardInterrupt:
        print("taskrl: interrupted; resume with `taskrl resume RUN_DIR`", file=sys.stderr)
        return 130
    except MemoryError:
        if debug:
            traceback.print_exc()
        print("taskrl: error: out of memory; use smaller sizes (n_envs, replay_size, "
              "batch_size, widths)", file=sys.stderr)
        return 1
    except Exception as exc:  # noqa: BLE001 - not a user error: one line (+ --debug)
        if debug:
            traceback.print_exc()
        print(f"taskrl: internal error: {type(exc).__name__}: {_one_line(exc)[:300]} (rerun "
              "with --debug for the traceback)", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
