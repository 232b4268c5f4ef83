"""`taskrl sweep`: grid parsing and typing, the manifest, one-line errors, --vectorize's hook,
a small grid sweep, and --resume after the driver is killed."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
import types
from pathlib import Path

import pytest
import yaml
from sweep_helpers import TRIAL, comparable, scratch_processes

from taskrl.cli import main
from taskrl.errors import TaskRLError
from taskrl.sweeps.plan import load_plan, parse_grid, plan_sweep, split_values


def _error(capsys: pytest.CaptureFixture[str], argv: list[str]) -> str:
    """The one stderr line of a failing `taskrl ARGV` (exit status 2)."""
    assert main(argv) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1, lines
    return lines[0]


def test_grid_values_split_at_top_level_commas() -> None:
    assert split_values("1e-3,3e-4") == ["1e-3", "3e-4"]
    assert split_values("[16,16],(32, 32),64") == ["16,16", "32, 32", "64"]
    assert parse_grid(["lr=1e-3,3e-4", "hidden=[16,16],[32]"]) == {
        "lr": ["1e-3", "3e-4"], "hidden": ["16,16", "32"]}
    for bad, match in [("lr", "not key=v1"), ("lr=", "not key=v1"), ("lr=1,,2", "not key=v1"),
                       ("seed=1,2", "--seeds"), ("lr=1,1", "repeats")]:
        with pytest.raises(TaskRLError, match=match):
            parse_grid([bad])
    with pytest.raises(TaskRLError, match="twice"):
        parse_grid(["lr=1", "lr=2"])


def test_plan_types_every_grid_point_and_names_trials(tmp_path: Path) -> None:
    plan = plan_sweep(tmp_path, "quickstart", ["total_steps=100"],
                      {"batch_size": ["16", "32"], "hidden": ["8,8"]}, [0, 1])
    assert [t.name for t in plan.trials] == [
        "batch_size=16_hidden=8-8_seed0", "batch_size=16_hidden=8-8_seed1",
        "batch_size=32_hidden=8-8_seed0", "batch_size=32_hidden=8-8_seed1"]
    assert plan.trials[2].overrides == ["seed=0", "total_steps=100", "batch_size=32",
                                        "hidden=8,8"]
    plan.write()
    again = load_plan(tmp_path)
    assert again.to_dict()["trials"] == plan.to_dict()["trials"]
    assert again.grid == plan.grid and again.seeds == [0, 1]
    no_grid = plan_sweep(tmp_path, "quickstart", [], {}, [3])
    assert [t.name for t in no_grid.trials] == ["seed3"]  # the layout before grids


@pytest.mark.parametrize("argv, start", [
    (["--grid", "nope=1,2"], "taskrl: error: --grid point nope=1: unknown config key 'nope'"),
    (["--grid", "batch_size=32,abc"],
     "taskrl: error: --grid point batch_size=abc: batch_size='abc' is not a valid int"),
    (["batch_size=8", "--grid", "batch_size=16,32"], "taskrl: error: batch_size given both"),
    (["--address", "x:1"], "taskrl: error: --address is for --backend ray"),
    (["--seeds", "0"], "taskrl: error: --seeds must be at least 1"),
    (["--vectorize", "--backend", "ray"], "taskrl: error: --vectorize runs a grid point's"),
])
def test_bad_sweeps_are_one_line_errors(argv: list[str], start: str, tmp_path: Path,
                                        capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "s"
    line = _error(capsys, ["sweep", "quickstart", *argv, "--out", str(out)])
    assert line.startswith(start), line
    assert not out.exists()


def test_resume_errors(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert _error(capsys, ["sweep", "--resume", str(tmp_path)]).startswith(
        f"taskrl: error: {tmp_path} is not a sweep dir (no sweep.json)")
    assert "give only --resume SWEEP_DIR" in _error(
        capsys, ["sweep", "quickstart", "--resume", str(tmp_path)])
    assert "give a PRESET" in _error(capsys, ["sweep"])


def test_ray_backend_without_ray_is_a_one_line_error(
        tmp_path: Path, capsys: pytest.CaptureFixture[str],
        monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` raises ImportError
    line = _error(capsys, ["sweep", "quickstart", "--backend", "ray", "--out",
                           str(tmp_path / "s")])
    assert line == ("taskrl: error: --backend ray needs Ray, which is not installed: pip "
                    "install 'taskrl[ray]' (or use --backend local)")
    assert not (tmp_path / "s").exists()


def test_vectorize_errors(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                          monkeypatch: pytest.MonkeyPatch) -> None:
    line = _error(capsys, ["sweep", "ppo-snakegather-quick", "--vectorize", "--out",
                           str(tmp_path / "a")])
    assert line.startswith("taskrl: error: --vectorize is for hindsight presets (a GHConfig); "
                           "ppo-snakegather-quick is a PPOConfig")
    monkeypatch.setitem(sys.modules, "taskrl.trainers.hindsight_vectorized", None)
    line = _error(capsys, ["sweep", "quickstart", "--vectorize", "--out", str(tmp_path / "b")])
    assert line.startswith("taskrl: error: --vectorize needs taskrl.trainers."
                           "hindsight_vectorized.run_vectorized, which this install lacks")


def test_vectorize_calls_run_vectorized_per_grid_point(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """plan4 interface 2: run_vectorized(preset, seeds, sweep_dir, overrides, run_dirs=) ->
    run dirs, one call per grid point, into the sweep's usual trial dirs."""
    calls = []

    def run_vectorized(preset: str, seeds: list[int], sweep_dir: Path, overrides: dict, *,
                       run_dirs: list[Path]) -> list[Path]:
        calls.append((preset, seeds, Path(sweep_dir), dict(overrides),
                      [Path(d).name for d in run_dirs]))
        for d in run_dirs:
            Path(d).mkdir(parents=True)
        return list(run_dirs)

    fake = types.ModuleType("taskrl.trainers.hindsight_vectorized")
    fake.run_vectorized = run_vectorized
    monkeypatch.setitem(sys.modules, "taskrl.trainers.hindsight_vectorized", fake)
    out = tmp_path / "v"
    assert main(["sweep", "quickstart", "total_steps=100", "--seeds", "2", "--grid",
                 "batch_size=16,32", "--vectorize", "--out", str(out)]) == 0
    names = [[f"batch_size={b}_seed{s}" for s in (0, 1)] for b in (16, 32)]
    assert calls == [
        ("quickstart", [0, 1], out, {"total_steps": "100", "batch_size": "16"}, names[0]),
        ("quickstart", [0, 1], out, {"total_steps": "100", "batch_size": "32"}, names[1])]
    trials = json.loads((out / "sweep.json").read_text())["trials"]
    assert [(t["state"], t["run_dir"]) for t in trials] == [
        ("done", n) for n in names[0] + names[1]]


@pytest.mark.slow
def test_grid_sweep_types_values_into_each_runs_config(tmp_path: Path) -> None:
    out = tmp_path / "g"
    assert main(["sweep", "quickstart", "total_steps=100", "warmup_steps=50", "hidden=8,8",
                 "eval_every=100", "--seeds", "1", "--jobs", "2", "--grid",
                 "batch_size=16,32", "--out", str(out)]) == 0
    manifest = json.loads((out / "sweep.json").read_text())
    assert [t["name"] for t in manifest["trials"]] == ["batch_size=16_seed0",
                                                       "batch_size=32_seed0"]
    for t, size in zip(manifest["trials"], (16, 32), strict=True):
        assert t["state"] == "done" and t["params"] == {"batch_size": str(size)}
        config = yaml.safe_load((out / t["run_dir"] / "config.yaml").read_text())
        assert config["batch_size"] == size and config["hidden"] == [8, 8]
        assert (out / t["log"]).is_file()


@pytest.mark.slow
def test_resume_after_the_driver_is_killed(tmp_path: Path, references: Path) -> None:
    """Kill `taskrl sweep` (SIGKILL) while seed1 runs and seed0 is done: its trial process dies
    with it; `--resume` reruns nothing finished and ends seed1 equal to an uninterrupted run."""
    out = tmp_path / "s"
    driver = subprocess.Popen(
        [sys.executable, "-m", "taskrl.cli", "sweep", "quickstart", *TRIAL, "--seeds", "2",
         "--jobs", "1", "--out", str(out)], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    deadline = time.time() + 300
    try:
        while time.time() < deadline and driver.poll() is None:
            time.sleep(0.2)
            try:
                states = [t["state"] for t in json.loads((out / "sweep.json").read_text())[
                    "trials"]]
            except (OSError, ValueError):
                continue
            if states == ["done", "running"] and list(
                    (out / "seed1" / "checkpoints").glob("ckpt_*.npz")):
                break
    finally:
        driver.send_signal(signal.SIGKILL)
        driver.wait()
    assert driver.returncode == -signal.SIGKILL, driver.stderr.read().decode()[-2000:]
    time.sleep(1.0)
    assert scratch_processes(str(out)) == []  # the trial died with its driver
    seed0 = (out / "seed0" / "metrics.jsonl").stat().st_mtime_ns
    assert len((out / "seed1" / "metrics.jsonl").read_text().splitlines()) < len(
        (references / "seed1" / "metrics.jsonl").read_text().splitlines())

    proc = subprocess.run([sys.executable, "-m", "taskrl.cli", "sweep", "--resume", str(out)],
                          capture_output=True, text=True, timeout=300, check=False,
                          env={**os.environ, "PYTHONUNBUFFERED": "1"})
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert f"resuming sweep {out}: 1 of 2 trials done (not rerun), 1 to run" in proc.stdout
    assert "started seed0" not in proc.stdout
    assert (out / "seed0" / "metrics.jsonl").stat().st_mtime_ns == seed0
    assert "resuming" in (out / "seed1.log").read_text()
    assert [t["state"] for t in json.loads((out / "sweep.json").read_text())["trials"]] == [
        "done", "done"]
    for s in (0, 1):
        assert comparable(out / f"seed{s}") == comparable(references / f"seed{s}"), s


@pytest.mark.slow
def test_vectorize_runs_the_real_vectorised_trainer(tmp_path: Path) -> None:
    """`--vectorize` end to end: both seeds trained as one group into the usual trial dirs."""
    pytest.importorskip("taskrl.trainers.hindsight_vectorized")
    out = tmp_path / "v"
    assert main(["sweep", "quickstart", "total_steps=100", "warmup_steps=50", "hidden=8,8",
                 "eval_every=100", "batch_size=16", "--seeds", "2", "--vectorize", "--out",
                 str(out)]) == 0
    manifest = json.loads((out / "sweep.json").read_text())
    assert [(t["name"], t["state"]) for t in manifest["trials"]] == [("seed0", "done"),
                                                                     ("seed1", "done")]
    for s in (0, 1):
        config = yaml.safe_load((out / f"seed{s}" / "config.yaml").read_text())
        assert config["seed"] == s and config["batch_size"] == 16
        assert comparable(out / f"seed{s}")["metrics"][-1]["env_steps"] >= 100


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_a_stop_signal_to_the_driver_checkpoints_every_trial(tmp_path: Path, references: Path,
                                                             sig: signal.Signals) -> None:
    """SIGTERM / SIGINT to `taskrl sweep` while both trials run: it passes the signal on, each
    trial checkpoints at its loop's end (exit 75, `stopped` in the manifest), the driver exits
    75 with the `--resume` command, and `--resume` ends both equal to uninterrupted runs."""
    out = tmp_path / "s"
    driver = subprocess.Popen(
        [sys.executable, "-m", "taskrl.cli", "sweep", "quickstart", *TRIAL, "--seeds", "2",
         "--jobs", "2", "--out", str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
        text=True)
    deadline = time.time() + 300
    while time.time() < deadline and driver.poll() is None:
        time.sleep(0.1)
        if all(list((out / f"seed{s}" / "checkpoints").glob("ckpt_*.npz")) for s in (0, 1)):
            break
    driver.send_signal(sig)
    code = driver.wait(timeout=120)
    err = driver.stderr.read()
    assert code == 75, err[-3000:]
    assert f"continue with `taskrl sweep --resume {out}`" in err.strip().splitlines()[-1]
    trials = json.loads((out / "sweep.json").read_text())["trials"]
    assert [t["state"] for t in trials] == ["stopped", "stopped"], trials
    assert scratch_processes(str(out)) == []
    for s in (0, 1):
        log = (out / f"seed{s}.log").read_text()
        assert f"stopped by {sig.name} at env step" in log, log[-2000:]
        step = int(log.split(f"stopped by {sig.name} at env step ")[1].split()[0])
        assert list((out / f"seed{s}" / "checkpoints").glob(f"ckpt_{step:010d}.npz"))
    proc = subprocess.run([sys.executable, "-m", "taskrl.cli", "sweep", "--resume", str(out)],
                          capture_output=True, text=True, timeout=300, check=False)
    assert proc.returncode == 0, proc.stderr[-3000:]
    for s in (0, 1):
        assert comparable(out / f"seed{s}") == comparable(references / f"seed{s}"), s


def test_one_valued_items_after_grid_are_fixed_overrides(tmp_path: Path) -> None:
    """`--grid relabeler=none,air total_steps=100 hidden=[8,8]`: one axis; the one-valued
    items are overrides of every trial, not axes (they used to join the grid silently)."""
    from taskrl.cli import build_parser
    from taskrl.sweeps.command import _new_plan, split_grid_tokens

    assert split_grid_tokens(["lr=1e-3,3e-4", "total_steps=100", "hidden=[8,8]"]) == (
        ["lr=1e-3,3e-4"], ["total_steps=100", "hidden=8,8"])
    args = build_parser().parse_args(
        ["sweep", "quickstart", "--seeds", "1", "--grid", "relabeler=none,air",
         "total_steps=100", "hidden=[8,8]", "--out", str(tmp_path / "s")])
    plan = _new_plan(args)
    assert plan.grid == {"relabeler": ["none", "air"]}
    assert [t.name for t in plan.trials] == ["relabeler=none_seed0", "relabeler=air_seed0"]
    assert all({"total_steps=100", "hidden=8,8"} <= set(t.overrides) for t in plan.trials)
