"""Issue 11: nothing lost, no traceback.

Bad input (every field of every config: wrong types, out-of-range values, NaN / inf, empty and
malformed syntax) and damaged run directories (torn jsonl, truncated / empty / foreign
checkpoints, garbage config.yaml) end in one line on stderr and a non-zero exit, with nothing
changed on disk; read-only commands never modify a run directory; a kill during a log write
and damaged newest checkpoints still resume to the metrics of an uninterrupted run."""

from __future__ import annotations

import contextlib
import functools
import hashlib
import io
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import typing
from dataclasses import fields
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from taskrl.checkpoint import list_checkpoints, load_checkpoint, save_checkpoint
from taskrl.cli import main
from taskrl.config import CONFIG_TYPES, FIELD_RANGES, Range
from taskrl.outputs import default_out
from taskrl.presets import get_preset
from taskrl.run import read_metrics
from taskrl.runlock import LOCK_NAME

TINY = [
    "total_steps=300", "warmup_steps=100", "hidden=16,16", "batch_size=32", "updates_per_loop=5",
    "n_candidates=10", "cache_size=20", "eval_every=100", "checkpoint_every=100", "eval_tasks=25",
]
PRESET_OF = {"hindsight": "quickstart", "ppo": "ppo-snakegather-quick",
             "hippo": "hippo-snakegather-quick", "vmpo": "vmpo-cue-gtrxl",
             "diayn": "diayn-snakegather-quick", "option_critic": "oc-snakegather-quick",
             "hiro": "hiro-snakegather-quick"}


# ---- helpers ------------------------------------------------------------------------------
def cli(*argv: str) -> tuple[int, str, str]:
    """``taskrl ARGV`` in this process: (exit status, stdout, stderr)."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main(list(argv))
        except SystemExit as exc:  # argparse usage errors
            code = exc.code if isinstance(exc.code, int) else 2
    return code, out.getvalue(), err.getvalue()


def assert_one_line_error(code: int, err: str, status: int = 2) -> str:
    assert code == status, err
    assert "Traceback" not in err, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("taskrl: error: "), err
    return lines[0]


def snapshot(root: Path) -> dict[str, str]:
    """Every path under ``root`` with the sha256 of its bytes (directories: ``dir``), but the
    one-writer lock file, which ``resume`` takes (and records its pid in) before it looks at
    anything else (taskrl.runlock)."""
    out = {}
    for p in sorted(root.rglob("*")):
        rel = str(p.relative_to(root))
        if rel == LOCK_NAME:
            continue
        out[rel] = "dir" if p.is_dir() else hashlib.sha256(p.read_bytes()).hexdigest()
    return out


def comparable(rows: list[dict]) -> list[dict]:
    return [{k: v for k, v in r.items() if not k.startswith("time/")} for r in rows]


@pytest.fixture(scope="module")
def good_run(tmp_path_factory) -> Path:
    """A finished tiny quickstart run: 300 env steps, checkpoints at 200 and 300."""
    run_dir = tmp_path_factory.mktemp("good") / "run"
    code, _, err = cli("train", "quickstart", *TINY, "--run-dir", str(run_dir), "--no-progress")
    assert code == 0, err
    assert [p.name for p in list_checkpoints(run_dir / "checkpoints")] == [
        "ckpt_0000000200.npz", "ckpt_0000000300.npz"]
    return run_dir


@pytest.fixture
def run_copy(good_run, tmp_path) -> Path:
    dst = tmp_path / "run"
    shutil.copytree(good_run, dst)
    return dst


# ---- 1: every field validated, before any file is written ---------------------------------
def _numeric(hint: Any) -> bool:
    args = [a for a in typing.get_args(hint) if a is not type(None)]
    base = args[0] if typing.get_origin(hint) is not tuple and args else hint
    return base in (int, float) or typing.get_origin(base) is tuple


def test_every_numeric_field_of_every_config_has_a_range() -> None:
    missing = [f"{cls.__name__}.{name}" for cls in CONFIG_TYPES.values()
               for name, hint in typing.get_type_hints(cls).items()
               if _numeric(hint) and name not in FIELD_RANGES]
    assert not missing, f"add these to taskrl.config.FIELD_RANGES: {missing}"


@pytest.mark.parametrize(("preset", "override", "expected"), [
    ("quickstart", "seed=-1", "seed must be in [0, 4294967295], got -1"),
    ("quickstart", "hidden=0", "hidden must be > 0 (each entry), got 0"),
    ("quickstart", "hidden=-4", "hidden must be > 0 (each entry), got -4"),
    ("quickstart", "algo=vmpo", "algo='vmpo' does not fit this config"),
    ("quickstart", "lr=nan", "lr must be a finite number, got nan"),
    ("quickstart", "tau=inf", "tau must be a finite number, got inf"),
    ("vmpo-hopper", "replay_ratio=nan", "replay_ratio must be a finite number"),
    ("vmpo-hopper", "sampler_workers=-1", "sampler_workers must be >= 0"),
    ("ppo-hopper", "value_hidden=", "value_hidden must be one or more"),
    ("ppo-hopper", "clip_eps=0", "clip_eps must be > 0"),
    ("ppo-hopper", "env=Nope-v9", "env='Nope-v9' is unknown"),
    ("hippo-snakegather-quick", "env=Nope", "env='Nope' is unknown"),
    ("vmpo-hopper", "env=Nope", "env='Nope' is unknown"),
    ("hippo-snakegather-quick", "skills_from=/no/such/run", "not a run directory"),
    ("ppo-hopper", "env=Hopper-v5:no_such_kwarg=1", "cannot make env"),
])
def test_issue_cases_fail_before_any_file_is_written(tmp_path, preset, override,
                                                     expected) -> None:
    code, _, err = cli("train", preset, override, "--run-dir", str(tmp_path / "r"))
    assert expected in assert_one_line_error(code, err)
    assert not (tmp_path / "r").exists()


@pytest.mark.parametrize("override", ["lr=0.1", "total_steps=1e6", "total_steps"])
def test_resume_takes_only_a_new_budget(tmp_path, override) -> None:
    code, _, err = cli("resume", str(tmp_path / "r"), override)
    assert "resume takes only total_steps=N" in assert_one_line_error(code, err)


def test_run_dir_naming_a_file_is_refused(tmp_path) -> None:
    (tmp_path / "f").write_text("mine")
    code, _, err = cli("train", "quickstart", "--run-dir", str(tmp_path / "f"))
    assert "is a file" in assert_one_line_error(code, err)
    code, _, err = cli("train", "quickstart", "--run-dir", str(tmp_path / "f" / "sub"))
    assert "not a writable directory" in assert_one_line_error(code, err)
    assert (tmp_path / "f").read_text() == "mine"


def test_a_failed_trainer_build_leaves_no_run_dir(tmp_path, monkeypatch) -> None:
    """A run dir exists only once the trainer is built; retrying the same --run-dir works."""
    import taskrl.run as run_mod
    from taskrl.errors import TaskRLError

    def broken(config):
        raise TaskRLError("simulated trainer failure")

    monkeypatch.setattr(run_mod, "make_trainer", broken)
    code, _, err = cli("train", "quickstart", "--run-dir", str(tmp_path / "r"))
    assert "simulated trainer failure" in assert_one_line_error(code, err)
    assert not (tmp_path / "r").exists()
    monkeypatch.undo()
    from taskrl.config import apply_overrides
    from taskrl.run import Run

    Run.create(apply_overrides(get_preset("quickstart"), TINY), tmp_path / "r")
    assert (tmp_path / "r" / "config.yaml").exists()


def test_internal_errors_are_one_line_and_debug_shows_the_traceback(monkeypatch) -> None:
    import taskrl.cli as cli_mod

    def boom(args):
        raise RuntimeError("kaputt\nsecond line")

    monkeypatch.setattr(cli_mod, "_cmd_list", boom)
    parser = cli_mod.build_parser
    monkeypatch.setattr(cli_mod, "build_parser", lambda: _with_fn(parser(), boom))
    code, _, err = cli("list")
    assert code == 1 and "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert "internal error: RuntimeError: kaputt second line" in err
    code, _, err = cli("list", "--debug")
    assert code == 1 and "Traceback" in err


def _with_fn(parser, fn):
    for action in parser._subparsers._group_actions:
        action.choices["list"].set_defaults(fn=fn)
    return parser


def test_usage_errors_are_one_line() -> None:
    for argv in (["no-such-command"], ["train"], ["transfer", "x", "--episodes", "abc"], []):
        assert_one_line_error(*cli(*argv)[::2])


# ---- 2: read-only commands never modify a run directory -----------------------------------
def test_eval_of_a_run_without_checkpoints_loses_nothing(run_copy) -> None:
    """The issue's data loss: eval used to truncate metrics.jsonl and evals.jsonl first."""
    shutil.rmtree(run_copy / "checkpoints")
    before = snapshot(run_copy)
    code, _, err = cli("eval", str(run_copy))
    assert "has no checkpoint" in assert_one_line_error(code, err)
    assert snapshot(run_copy) == before
    assert len(read_metrics(run_copy)) > 1


def test_read_only_commands_on_a_good_run(run_copy, tmp_path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)  # default outputs go to ./taskrl-results
    before = snapshot(run_copy)
    out = tmp_path / "out"
    code, _, err = cli("eval", str(run_copy), "--out", str(out / "final.json"))
    assert code == 0, err
    assert snapshot(run_copy) == before
    final = json.loads((out / "final.json").read_text())
    evals = [r for r in read_metrics(run_copy) if "eval_return" in r]
    assert final["env_steps"] == 300
    assert final["eval_return"] == pytest.approx(evals[-1]["eval_return"], rel=1e-5)
    # Default output: taskrl-results/<run>-<hash of its path>/final.json in the current
    # directory, not the run; a second eval does not replace it without --force.
    code, _, err = cli("eval", str(run_copy))
    assert code == 0, err
    assert snapshot(run_copy) == before
    default = tmp_path / default_out([run_copy]) / "final.json"
    assert default.parent.name.startswith(f"{run_copy.name}-")
    assert json.loads(default.read_text())["env_steps"] == 300
    stamp = default.stat().st_mtime_ns
    msg = assert_one_line_error(*cli("eval", str(run_copy))[::2])
    assert "already exists" in msg and "--force" in msg and default.stat().st_mtime_ns == stamp
    code, _, err = cli("eval", str(run_copy), "--force")
    assert code == 0, err
    for argv in (["report", str(run_copy)], ["report", str(run_copy), "--out", str(out / "r")],
                 ["list"], ["list", "all"]):
        code, _, err = cli(*argv)
        assert code == 0, err
        assert snapshot(run_copy) == before, argv
    for argv in (["transfer", str(run_copy), "--out", str(out)],
                 ["skills", str(run_copy), "--out", str(out)]):  # not PPO / HiPPO runs
        assert_one_line_error(*cli(*argv)[::2])
        assert snapshot(run_copy) == before, argv


@pytest.fixture(scope="module")
def hippo_run(tmp_path_factory) -> Path:
    run_dir = tmp_path_factory.mktemp("hippo") / "run"
    code, _, err = cli("train", "hippo-snakegather-quick", "env=SnakeGather:max_episode_steps=30",
                       "n_envs=2", "rollout_length=32", "p_min=2", "p_max=4", "n_epochs=1",
                       "n_minibatches=2",
                       "total_steps=64", "eval_every=64", "checkpoint_every=64",
                       "eval_episodes=1", "--run-dir", str(run_dir), "--no-progress")
    assert code == 0, err
    return run_dir


def test_transfer_and_skills_change_nothing(hippo_run, tmp_path) -> None:
    before = snapshot(hippo_run)
    code, _, err = cli("skills", str(hippo_run), "--out", str(tmp_path / "s"))
    assert code == 0, err
    code, _, err = cli("transfer", str(hippo_run), "--episodes", "1", "--perturb", "mass=1.5",
                       "--out", str(tmp_path / "t"))
    assert code == 0, err
    assert snapshot(hippo_run) == before


# ---- 3: torn writes -----------------------------------------------------------------------
KILL_DURING_WRITE = """
import json, os, signal, sys
from taskrl.cli import main
from taskrl.run import Run

real_log = Run._log

def torn_log(self, writer, row):
    if row["env_steps"] > 200:  # after the checkpoint at 200: write half a row, then die
        line = json.dumps(row) + "\\n"
        with open(self.metrics_path, "a") as f:
            f.write(line[: len(line) // 2])
            f.flush()
        os.kill(os.getpid(), signal.SIGKILL)
    real_log(self, writer, row)

Run._log = torn_log
sys.exit(main(sys.argv[1:]))
"""


def test_kill_during_a_log_write_resumes_to_the_uninterrupted_metrics(good_run, tmp_path
                                                                      ) -> None:
    killed = tmp_path / "killed"
    proc = subprocess.run([sys.executable, "-c", KILL_DURING_WRITE, "train", "quickstart",
                           *TINY, "--run-dir", str(killed), "--no-progress"],
                          capture_output=True, text=True, timeout=600, check=False)
    assert proc.returncode == -signal.SIGKILL, proc.stderr
    text = (killed / "metrics.jsonl").read_text()
    assert not text.endswith("\n")  # the torn row is there
    assert list_checkpoints(killed / "checkpoints")[-1].name == "ckpt_0000000200.npz"
    assert comparable(read_metrics(killed)) == comparable(read_metrics(good_run))[
        :len(read_metrics(killed))]  # readers skip the torn line
    code, _, err = cli("resume", str(killed), "--no-progress")
    assert code == 0, err
    assert "torn last line" in err
    assert comparable(read_metrics(killed)) == comparable(read_metrics(good_run))
    assert (killed / "metrics.jsonl").read_text().endswith("\n")
    _same_final_checkpoint(good_run, killed)


def test_torn_evals_line_and_extra_rows_are_cut_back(run_copy, good_run) -> None:
    """A kill between the evals.jsonl and metrics.jsonl appends, mid-row."""
    with open(run_copy / "eval" / "evals.jsonl", "a") as f:
        f.write('{"env_steps": 400, "eval_ret')
    (run_copy / "checkpoints" / "ckpt_0000000300.npz").unlink()
    code, _, err = cli("resume", str(run_copy), "--no-progress")
    assert code == 0, err
    assert comparable(read_metrics(run_copy)) == comparable(read_metrics(good_run))
    assert ((run_copy / "eval" / "evals.jsonl").read_text()
            == (good_run / "eval" / "evals.jsonl").read_text())


def _same_final_checkpoint(a_dir: Path, b_dir: Path) -> None:
    a, _ = load_checkpoint(list_checkpoints(a_dir / "checkpoints")[-1])
    b, _ = load_checkpoint(list_checkpoints(b_dir / "checkpoints")[-1])
    assert a.keys() == b.keys()
    for k in a:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)


# ---- 4: damaged checkpoints ---------------------------------------------------------------
def _truncate(path: Path) -> None:
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])


def _empty(path: Path) -> None:
    path.write_bytes(b"")


def _headerless(path: Path) -> None:
    with open(path, "wb") as f:
        np.savez(f, a=np.zeros(3))


def _wrong_shape(path: Path) -> None:
    arrays, meta = load_checkpoint(path)
    key = min(k for k in arrays if k.startswith("agent/"))
    arrays[key] = np.zeros((*arrays[key].shape, 2), arrays[key].dtype)
    save_checkpoint(path, arrays, meta)


def _missing_array(path: Path) -> None:
    arrays, meta = load_checkpoint(path)
    arrays.pop(max(arrays))
    save_checkpoint(path, arrays, meta)


def _wrong_step(path: Path) -> None:
    arrays, meta = load_checkpoint(path)
    meta["trainer"]["env_steps"] = 123
    save_checkpoint(path, arrays, meta)


def _garbage(path: Path) -> None:
    path.write_bytes(bytes(range(256)) * 8)


DAMAGES = {"truncated": _truncate, "empty": _empty, "headerless": _headerless,
           "wrong_shape": _wrong_shape, "missing_array": _missing_array,
           "wrong_step": _wrong_step, "garbage": _garbage}


@pytest.mark.parametrize("damage", ["truncated", "empty", "wrong_shape"])
def test_resume_falls_back_to_the_newest_good_checkpoint(run_copy, good_run, damage) -> None:
    newest = run_copy / "checkpoints" / "ckpt_0000000300.npz"
    DAMAGES[damage](newest)
    code, _, err = cli("resume", str(run_copy), "--no-progress")
    assert code == 0, err
    assert "skipped damaged checkpoint ckpt_0000000300.npz" in err
    assert "using ckpt_0000000200.npz" in err
    assert (run_copy / "checkpoints" / "ckpt_0000000300.npz.bad").exists()
    assert comparable(read_metrics(run_copy)) == comparable(read_metrics(good_run))
    _same_final_checkpoint(good_run, run_copy)


@pytest.mark.parametrize("damage", sorted(DAMAGES))
def test_no_good_checkpoint_changes_nothing(run_copy, tmp_path, damage) -> None:
    for path in list_checkpoints(run_copy / "checkpoints"):
        DAMAGES[damage](path)
    before = snapshot(run_copy)
    for argv in (["resume", str(run_copy), "--no-progress"],
                 ["eval", str(run_copy), "--out", str(tmp_path / "f.json")]):
        line = assert_one_line_error(*cli(*argv)[::2])
        assert "no usable checkpoint" in line and "nothing was changed" in line
        assert snapshot(run_copy) == before
    assert not (tmp_path / "f.json").exists()


def test_eval_uses_the_newest_good_checkpoint_without_renaming(run_copy, tmp_path) -> None:
    _truncate(run_copy / "checkpoints" / "ckpt_0000000300.npz")
    before = snapshot(run_copy)
    code, _, err = cli("eval", str(run_copy), "--out", str(tmp_path / "f.json"))
    assert code == 0, err
    assert "using ckpt_0000000200.npz" in err
    assert json.loads((tmp_path / "f.json").read_text())["env_steps"] == 200
    assert snapshot(run_copy) == before


# ---- damaged config.yaml and logs ---------------------------------------------------------
CONFIG_DAMAGES = {
    "bad_yaml": b"algo: [hindsight\n", "scalar": b"42\n", "list": b"- 1\n- 2\n",
    "empty": b"", "binary": bytes(range(128, 256)),
    "total_steps_abc": None, "unknown_key": None, "algo_mismatch": None, "nan_lr": None,
}


def _damage_config(run_dir: Path, kind: str) -> None:
    path = run_dir / "config.yaml"
    text = path.read_text()
    edits = {"total_steps_abc": ("total_steps: 300", "total_steps: abc"),
             "unknown_key": ("seed: 0", "seed: 0\nlearning_rate: 1"),
             "algo_mismatch": ("algo: hindsight", "algo: vmpo"),
             "nan_lr": (r"(?m)^lr: .*$", "lr: .nan")}
    if kind in edits:
        old, new = edits[kind]
        damaged_text = re.sub(old, new, text, count=1)
        assert damaged_text != text, (kind, text)
        path.write_text(damaged_text)
    else:
        path.write_bytes(CONFIG_DAMAGES[kind])


@pytest.mark.parametrize("kind", sorted(CONFIG_DAMAGES))
def test_damaged_config_is_one_line_and_changes_nothing(run_copy, tmp_path, kind) -> None:
    _damage_config(run_copy, kind)
    before = snapshot(run_copy)
    for argv in (["resume", str(run_copy), "--no-progress"],
                 ["eval", str(run_copy), "--out", str(tmp_path / "f.json")],
                 ["report", str(run_copy), "--out", str(tmp_path / "rep")]):
        line = assert_one_line_error(*cli(*argv)[::2])
        assert "config.yaml" in line, line
        assert snapshot(run_copy) == before


def test_damaged_middle_log_line_is_one_line_and_changes_nothing(run_copy, tmp_path) -> None:
    path = run_copy / "metrics.jsonl"
    lines = path.read_text().splitlines(keepends=True)
    lines[2] = "{not json\n"
    path.write_text("".join(lines))
    before = snapshot(run_copy)
    for argv in (["resume", str(run_copy), "--no-progress"],
                 ["report", str(run_copy), "--out", str(tmp_path / "rep")]):
        assert "line 3 is damaged" in assert_one_line_error(*cli(*argv)[::2])
        assert snapshot(run_copy) == before


# ---- 5: property-based: every field of every config, damaged run dirs ---------------------
_BAD_SYNTAX = ["", "=", "=1", "lr", "lr==1", " lr=1", "LR=1", "lr=1=2", "-", "--lr=1",
               "lr:1", "lr = 1"]
_BAD_NUMBER = ["abc", "", "nan", "-nan", "inf", "-inf", "1e400", "-1e400", "1,2", "true",
               "0x10", "1_0e", "[1]", "∞"]
_BAD_BOOL = ["maybe", "2", "", "nan", "-1", "on", "truee"]
_BAD_TUPLE = ["", "abc", "0", "-4", "1.5", "16,,0", "()", "(,)", "nan", "1e400", "16;16",
              "true", "8,-1"]
_BAD_NAMES = {"agent": ["", "ppo", "sacc"], "relabeler": ["", "best", "AIR"],
              "core": ["", "lstm", "MLP"], "objective": ["", "ppo", "HiPPO"],
              "algo": ["", "gh_sac", "sac", "HINDSIGHT"], "env": [
                  "", "Nope", ":", "PointReacher:bogus=1", "SnakeGather:max_episode_steps=x",
                  "Hopper-v5:no_such_kwarg=1"],
              "skills_from": ["/no/such/run"], "schedule": ["", "MLSH", "options"],
              "disc_input": ["", "xy", "ROBOT"], "goal_space": ["", "xy", "COM"],
              "mi_bonus": ["", "snn", "GRID"]}


def _out_of_range(rng: Range, integer: bool) -> st.SearchStrategy[str]:
    """Values just and far outside ``rng`` (as strings)."""
    parts = []
    if rng.low is not None:
        if integer:
            top = int(np.floor(rng.low)) if rng.low_open else int(np.ceil(rng.low)) - 1
            parts.append(st.integers(max_value=top, min_value=top - 10**12))
        else:
            parts.append(st.floats(max_value=rng.low, exclude_max=not rng.low_open,
                                   allow_nan=False, allow_infinity=False, min_value=-1e300))
    if rng.high is not None:
        if integer:
            bottom = int(np.ceil(rng.high)) if rng.high_open else int(np.floor(rng.high)) + 1
            parts.append(st.integers(min_value=bottom, max_value=bottom + 10**12))
        else:
            parts.append(st.floats(min_value=rng.high, exclude_min=not rng.high_open,
                                   allow_nan=False, allow_infinity=False, max_value=1e300))
    return st.one_of(parts).map(repr) if parts else st.nothing()


def _bad_values(name: str, hint: Any) -> st.SearchStrategy[str]:
    args = [a for a in typing.get_args(hint) if a is not type(None)]
    base = args[0] if type(None) in typing.get_args(hint) else hint
    rng = FIELD_RANGES.get(name)
    if base is bool:
        return st.sampled_from(_BAD_BOOL)
    if base in (int, float):
        options = [st.sampled_from(_BAD_NUMBER)]
        if base is int:
            options.append(st.sampled_from(["1.5", "-0.5", "2.000001"]))
        if rng is not None:
            options.append(_out_of_range(rng, base is int))
        return st.one_of(options)
    if typing.get_origin(base) is tuple:
        bad_lists = st.lists(st.integers(-5, 64), min_size=1, max_size=4).filter(
            lambda xs: min(xs) < 1).map(lambda xs: ",".join(map(str, xs)))
        return st.one_of(st.sampled_from(_BAD_TUPLE), bad_lists)
    return st.sampled_from(_BAD_NAMES[name]) if name in _BAD_NAMES else st.nothing()


@functools.cache
def _field_cases() -> tuple[tuple[str, str, Any], ...]:
    """(algo, field, type hint) of every config field; cached: the property test draws from it
    once per example, and resolving the hints of every config costs ≈ 0.25 s."""
    cases = []
    for algo, cls in CONFIG_TYPES.items():
        hints = typing.get_type_hints(cls)
        cases += [(algo, f.name, hints[f.name]) for f in fields(cls)
                  if f.name != "preset"]  # any string names a preset
    return tuple(cases)


@st.composite
def bad_overrides(draw) -> tuple[str, list[str]]:
    """A preset and overrides of which at least one is invalid (the others valid or not)."""
    algo, name, hint = draw(st.sampled_from(_field_cases()))
    bad = draw(st.one_of(_bad_values(name, hint).map(lambda v: f"{name}={v}"),
                         st.sampled_from(_BAD_SYNTAX)))
    return PRESET_OF[algo], [bad]


def test_every_field_has_bad_values() -> None:
    """The generator below covers every field (but ``preset``) of every config."""
    for algo, name, hint in _field_cases():
        assert not _bad_values(name, hint).is_empty, (algo, name)


def _fixed_bad_values(name: str, hint: Any) -> list[str]:
    args = [a for a in typing.get_args(hint) if a is not type(None)]
    base = args[0] if type(None) in typing.get_args(hint) else hint
    rng = FIELD_RANGES.get(name)
    if base is bool:
        return _BAD_BOOL
    if base in (int, float):
        edge = []
        if rng is not None and rng.low is not None:
            edge.append(repr(rng.low if rng.low_open else rng.low - (1 if base is int else
                                                                     1e-9)))
        if rng is not None and rng.high is not None:
            edge.append(repr(rng.high if rng.high_open else rng.high + (1 if base is int else
                                                                        1e-9)))
        return _BAD_NUMBER + edge + (["1.5"] if base is int else [])
    if typing.get_origin(base) is tuple:
        return _BAD_TUPLE
    return _BAD_NAMES.get(name, [])


MAY_BE_NEGATIVE = {"init_log_std", "target_entropy"}
"""The only numeric fields where a negative value means something (a log std, SAC's target
entropy, usually -action_dim): independent of FIELD_RANGES, so a wrong entry there shows."""


def test_numeric_fields_reject_negative_values() -> None:
    from taskrl.config import apply_overrides
    from taskrl.errors import TaskRLError

    accepted = []
    for algo, name, hint in _field_cases():
        if _numeric(hint) and name not in MAY_BE_NEGATIVE:
            with contextlib.suppress(TaskRLError):
                apply_overrides(get_preset(PRESET_OF[algo]), [f"{name}=-1"])
                accepted.append(f"{algo} {name}=-1")
    assert not accepted, accepted


def test_every_field_rejects_every_fixed_bad_value() -> None:
    """Exhaustive companion of the property test: each field x each listed bad value, and the
    values just outside its range."""
    from taskrl.config import apply_overrides
    from taskrl.errors import TaskRLError

    accepted = []
    for algo, name, hint in _field_cases():
        config = get_preset(PRESET_OF[algo])
        for raw in _fixed_bad_values(name, hint):
            try:
                apply_overrides(config, [f"{name}={raw}"])
            except TaskRLError:
                continue
            except Exception as exc:  # noqa: BLE001 - collected: any other type is a failure
                accepted.append(f"{algo} {name}={raw}: {type(exc).__name__}")
                continue
            if name != "skills_from" and not name.startswith("env"):
                accepted.append(f"{algo} {name}={raw}")
    assert not accepted, accepted


@settings(max_examples=150, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.too_slow])
@pytest.mark.slow
@given(case=bad_overrides())
def test_property_bad_overrides_fail_cleanly_and_write_nothing(case) -> None:
    preset, overrides = case
    with tempfile.TemporaryDirectory() as tmp:
        run_dir = Path(tmp) / "r"
        code, out, err = cli("train", preset, *overrides, "--run-dir", str(run_dir),
                             "--no-progress")
        assert_one_line_error(code, err)
        assert not run_dir.exists() and os.listdir(tmp) == []
        assert out == ""


FATAL = {"config", "checkpoints", "log_middle", "no_checkpoints"}


@st.composite
def damaged(draw) -> tuple[list[tuple[str, Any]], str]:
    """A list of damages to a run dir (at least one that stops the command) and a command."""
    command = draw(st.sampled_from(["resume", "eval", "report", "transfer", "skills"]))
    fatal_kinds = {"resume": ["config", "checkpoints", "log_middle"],
                   "report": ["config", "log_middle"]}.get(
        command, ["config", "checkpoints", "no_checkpoints"])  # eval, transfer, skills
    damages = [(k, draw(_damage_arg(k))) for k in
               draw(st.lists(st.sampled_from(fatal_kinds), min_size=1, max_size=2, unique=True))]
    if draw(st.booleans()):
        damages.append(("torn", draw(st.integers(1, 40))))
    return damages, command


def _damage_arg(kind: str) -> st.SearchStrategy[Any]:
    if kind == "config":
        return st.one_of(st.sampled_from(sorted(CONFIG_DAMAGES)),
                         st.binary(min_size=1, max_size=64).map(lambda b: ("raw", b)))
    if kind == "checkpoints":
        return st.one_of(st.sampled_from(sorted(DAMAGES)), st.integers(0, 2000))
    return st.just(None)


def _apply(run_dir: Path, kind: str, arg: Any) -> None:
    if kind == "config":
        if isinstance(arg, tuple):
            # random bytes that happen to be a valid config are not damage: keep them bad
            (run_dir / "config.yaml").write_bytes(b"\x00" + arg[1])
        else:
            _damage_config(run_dir, arg)
    elif kind == "checkpoints":
        for path in list_checkpoints(run_dir / "checkpoints"):
            if isinstance(arg, int):
                path.write_bytes(path.read_bytes()[:arg])
            else:
                DAMAGES[arg](path)
    elif kind == "no_checkpoints":
        shutil.rmtree(run_dir / "checkpoints")
    elif kind == "log_middle":
        path = run_dir / "metrics.jsonl"
        lines = path.read_text().splitlines(keepends=True)
        lines[1] = lines[1][: len(lines[1]) // 2] + "\n"
        path.write_text("".join(lines))
    elif kind == "torn":
        with open(run_dir / "metrics.jsonl", "a") as f:
            f.write('{"env_steps": 400, "loop": 21, "q_loss": 0.1}'[:arg])


@settings(max_examples=30, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(case=damaged())
def test_property_damaged_run_dirs_fail_cleanly_and_change_nothing(good_run, case) -> None:
    damages, command = case
    with tempfile.TemporaryDirectory() as tmp:
        run_dir = Path(tmp) / "run"
        shutil.copytree(good_run, run_dir)
        for kind, arg in damages:
            _apply(run_dir, kind, arg)
        before = snapshot(run_dir)
        argv = {"resume": ["resume", str(run_dir), "--no-progress"],
                "eval": ["eval", str(run_dir), "--out", str(Path(tmp) / "f.json")],
                "report": ["report", str(run_dir), "--out", str(Path(tmp) / "rep")],
                "transfer": ["transfer", str(run_dir), "--episodes", "1", "--out",
                             str(Path(tmp) / "t")],
                "skills": ["skills", str(run_dir), "--out", str(Path(tmp) / "s")]}[command]
        assert_one_line_error(*cli(*argv)[::2])
        assert snapshot(run_dir) == before
        assert sorted(os.listdir(tmp)) == ["run"]


# ---- 7: NaN guard for the simulators ------------------------------------------------------
@pytest.fixture
def poison(monkeypatch) -> dict[str, Any]:
    """While ``poison["on"]``, every PointReacher step of this process returns a NaN
    observation (``poison["what"] == "obs"``) or an infinite reward."""
    from taskrl.tasks.point import PointReacher

    state: dict[str, Any] = {"on": False, "what": "obs"}
    real_step = PointReacher.step

    def step(self, action):
        obs, r, term, trunc, info = real_step(self, action)
        if state["on"]:
            if state["what"] == "obs":
                obs = obs.copy()
                obs[0] = np.nan
            else:
                r = float("inf")
        return obs, r, term, trunc, info

    monkeypatch.setattr(PointReacher, "step", step)
    return state


def _poison_after(trainer: Any, steps: int, state: dict[str, Any]) -> None:
    """Turn the poison on once a train loop has ended past ``steps`` env steps."""
    real_loop = trainer.train_loop

    def loop():
        metrics = real_loop()
        state["on"] = state["on"] or trainer.env_steps > steps
        return metrics

    trainer.train_loop = loop


@pytest.mark.parametrize("what", ["obs", "reward"])
def test_non_finite_env_output_stops_the_hindsight_run(tmp_path, poison, what) -> None:
    from taskrl.config import apply_overrides
    from taskrl.run import NonFiniteLossError, Run

    run = Run.create(apply_overrides(get_preset("quickstart"), TINY), tmp_path / "r")
    poison["what"] = what
    _poison_after(run.trainer, 200, poison)
    with pytest.raises(NonFiniteLossError) as info:
        run.train(progress=False)
    msg = str(info.value)
    assert msg.startswith("env PointReacher") and " (sampler env 0, task id 0) returned" in msg, msg
    assert "on task z=[" in msg, msg
    assert ("observation" if what == "obs" else "reward") in msg
    assert "after env step 2" in msg  # 220, the steps when the poisoned loop began
    assert "kept its last good checkpoint" in msg and "ckpt_0000000200.npz" in msg
    assert list_checkpoints(run.ckpt_dir)[-1].name == "ckpt_0000000200.npz"


@pytest.mark.parametrize("when", ["train", "eval"])
def test_non_finite_env_output_stops_a_sampler_run(tmp_path, poison, when) -> None:
    """PPO (the shared-memory sampler's path, like HiPPO and V-MPO): in a train loop, or in
    the evaluation that precedes a checkpoint (which then is not written)."""
    from taskrl.config import apply_overrides
    from taskrl.run import NonFiniteLossError, Run

    cfg = apply_overrides(get_preset("ppo-snakegather-quick"), [
        "env=PointReacher", "n_envs=2", "rollout_length=16", "n_epochs=1", "n_minibatches=2",
        "total_steps=128", "eval_every=64", "checkpoint_every=64", "eval_episodes=1"])
    run = Run.create(cfg, tmp_path / "r")
    _poison_after(run.trainer, 64 if when == "train" else 32, poison)
    with pytest.raises(NonFiniteLossError) as info:
        run.train(progress=False)
    msg = str(info.value)
    assert msg.startswith("env PointReacher (sampler env "), msg
    assert "task id 0) returned a non-finite observation" in msg
    assert list_checkpoints(run.ckpt_dir)[-1].name == "ckpt_0000000064.npz" if when == "train" \
        else not list_checkpoints(run.ckpt_dir), msg


def test_non_finite_env_is_one_line_from_the_cli(tmp_path, poison) -> None:
    poison["on"] = True
    code, _, err = cli("train", "quickstart", *TINY, "--run-dir", str(tmp_path / "r"),
                       "--no-progress")
    _progress, line = err.strip().splitlines()  # "training quickstart in ...", the error
    assert_one_line_error(code, line)
    assert "returned a non-finite observation" in line and "has no checkpoint yet" in line
