"""`taskrl transfer` (thesis 001 Table 2.1): a trained run evaluated on the initial env and on
each perturbed env; files, columns, % change arithmetic, CLI and one-line errors."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from taskrl.analysis.transfer import (
    DEFAULT_SEED,
    load_trained_run,
    transfer_table,
    write_transfer,
)
from taskrl.cli import main
from taskrl.config import PPOConfig
from taskrl.errors import TaskRLError
from taskrl.outputs import default_out
from taskrl.run import Run
from taskrl.tasks.registry import make_env
from taskrl.trainers.ppo import ActionRepeat

# Dense reward (1 per step until the pole falls), so returns and % changes are non-trivial.
ENV = "InvertedPendulum-v5"


def _config(**kw) -> PPOConfig:
    return PPOConfig(preset="transfer-test", env=ENV, n_envs=2, rollout_length=16,
                     action_repeat=2, policy_hidden=(16,), value_hidden=(16,), n_epochs=1,
                     n_minibatches=2, total_steps=64, eval_every=64, checkpoint_every=64,
                     eval_episodes=1, **kw).validate()


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    run_dir = tmp_path_factory.mktemp("transfer") / "ppo"
    Run.create(_config(), run_dir).train(progress=False)
    return run_dir


def _check_arithmetic(rows: list[dict]) -> None:
    init = rows[0]
    assert init["perturbation"] == "initial" and init["kind"] is None
    for row in rows:
        assert row["return_mean"] == pytest.approx(np.mean(row["returns"]))
        assert row["return_std"] == pytest.approx(np.std(row["returns"]))
    for row in rows[1:]:
        expected = 100 * (row["return_mean"] - init["return_mean"]) / abs(init["return_mean"])
        assert row["change_pct"] == pytest.approx(expected)


def test_each_row_is_evaluated_on_its_perturbed_env(trained, monkeypatch) -> None:
    """A stand-in evaluate_on that returns the robot's total mass: mass ×2 must read +100 %,
    other kinds 0 %; it gets the trainer's wrapper (action repeat 2), episodes and seed."""
    run = load_trained_run(trained)
    calls = []

    def fake(env, episodes, seed):
        calls.append((env, episodes, seed))
        return [float(env.unwrapped.model.body_mass[1:].sum())] * episodes

    monkeypatch.setattr(run.trainer, "evaluate_on", fake)
    rows = transfer_table(run, ["mass=2", "damping=0.5"], episodes=3, seed=7)
    assert [r["perturbation"] for r in rows] == ["initial", "mass ×2", "damping ×0.5"]
    assert [r["change_pct"] for r in rows] == pytest.approx([0.0, 100.0, 0.0])
    assert len(calls) == 3
    for env, episodes, seed in calls:
        assert isinstance(env, ActionRepeat) and env.k == 2
        assert (episodes, seed) == (3, 7)
    _check_arithmetic(rows)


def test_files_columns_and_change_arithmetic_for_two_runs(trained, tmp_path) -> None:
    shutil.copytree(trained, tmp_path / "hippo")  # a second run: the same policy, another name
    out = write_transfer([trained, tmp_path / "hippo"], ["mass=5", "damping=5"], episodes=2,
                         out=tmp_path / "table")
    assert out.json_path == tmp_path / "table" / "transfer.json"
    data = json.loads(out.json_path.read_text())
    assert data["episodes"] == 2 and data["seed"] == DEFAULT_SEED
    assert [r["name"] for r in data["runs"]] == ["ppo", "hippo"]
    for res in data["runs"]:
        rows = res["rows"]
        assert [r["perturbation"] for r in rows] == ["initial", "mass ×5", "damping ×5"]
        assert all(len(r["returns"]) == 2 for r in rows)
        _check_arithmetic(rows)
        assert res["env"] == ENV and res["env_steps"] == 64
    # same policy and same reset seeds: both runs give the same numbers
    assert data["runs"][0]["rows"] == data["runs"][1]["rows"]
    rows = data["runs"][0]["rows"]
    assert rows[0]["return_mean"] > 0
    assert any(r["return_mean"] != rows[0]["return_mean"] for r in rows[1:])  # dynamics matter

    md = out.md_path.read_text()
    assert md == out.markdown
    table = [line for line in md.splitlines() if line.startswith("|")]
    assert table[0] == ("| perturbation | ppo return | ppo Δ vs initial | hippo return | "
                        "hippo Δ vs initial |")
    assert len(table) == 2 + 3
    cells = [c.strip() for c in table[3].strip("|").split("|")]
    assert cells[0] == "mass ×5"
    assert cells[1] == f"{rows[1]['return_mean']:.3f} ± {rows[1]['return_std']:.3f}"
    assert cells[2] == f"{rows[1]['change_pct']:+.1f}%"
    assert [c.strip() for c in table[2].strip("|").split("|")][2] == "—"


def test_initial_row_matches_a_direct_evaluation(trained) -> None:
    run = load_trained_run(trained)
    rows = transfer_table(run, ["friction=2"], episodes=2, seed=11)
    direct = run.trainer.evaluate_on(run.trainer.env_wrapper(make_env(ENV)), 2, 11)
    assert rows[0]["returns"] == direct


def test_cli_prints_the_table_and_writes_outside_the_run(trained, capsys, tmp_path,
                                                         monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    before = sorted(p.name for p in trained.rglob("*"))
    assert main(["transfer", str(trained), "--episodes", "2", "--perturb", "mass=2",
                 "--perturb", "inertia=0.5"]) == 0
    out = capsys.readouterr().out
    assert "| initial |" in out and "| mass ×2 |" in out and "| inertia ×0.5 |" in out
    md = tmp_path / default_out([trained]) / "transfer.md"
    assert md.exists() and md.with_suffix(".json").exists()
    assert sorted(p.name for p in trained.rglob("*")) == before
    assert md.read_text() in out


def _error(capsys, argv: list[str]) -> str:
    code = main(argv)
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert len(err.splitlines()) == 1, err
    return err


@pytest.mark.parametrize(
    ("extra", "expected"),
    [(["--perturb", "gravity=2"], "unknown perturbation kind 'gravity'; use one of mass"),
     (["--perturb", "mass=0"], "must be a finite number > 0"),
     (["--perturb", "mass=-2"], "must be a finite number > 0"),
     (["--perturb", "mass"], "write KIND=FACTOR"),
     (["--episodes", "0"], "episodes must be a positive integer")],
)
def test_cli_bad_input_is_a_one_line_error(trained, capsys, extra, expected) -> None:
    assert expected in _error(capsys, ["transfer", str(trained), *extra])


def test_cli_run_dirs_without_checkpoint_or_config(trained, tmp_path, capsys) -> None:
    Run.create(_config(), tmp_path / "fresh")  # config.yaml, no checkpoint yet
    err = _error(capsys, ["transfer", str(trained), str(tmp_path / "fresh")])
    assert "has no checkpoint" in err and "train it first" in err
    assert "not a run directory" in _error(capsys, ["transfer", str(tmp_path / "nope")])


def test_a_trainer_without_evaluate_on_is_refused(trained, monkeypatch) -> None:
    from taskrl.checkpoint import list_checkpoints, load_checkpoint

    state, header = load_checkpoint(list_checkpoints(trained / "checkpoints")[-1])

    class NoEval:  # the Trainer protocol's state methods (resume verifies against them)
        env_steps = 0

        def state_arrays(self):
            return state

        def state_meta(self):
            return header["trainer"]

        def load_state(self, arrays, meta) -> None:
            pass

    monkeypatch.setattr("taskrl.run.make_trainer", lambda config: NoEval())
    with pytest.raises(TaskRLError, match=r"has no evaluate_on\(env, episodes, seed\)"):
        load_trained_run(trained)


def test_markdown_marks_no_ops_zero_initial_and_missing_rows() -> None:
    from taskrl.analysis.transfer import transfer_markdown

    def row(label, kind, mean, change, changed=3):
        return {"perturbation": label, "kind": kind, "factor": 1.5, "return_mean": mean,
                "return_std": 0.0, "change_pct": change, "changed_entries": changed,
                "returns": [mean]}

    snake = {"name": "snake", "env": "SnakeGather", "env_steps": 10, "run_dir": "a",
             "rows": [row("initial", None, 0.0, 0.0), row("damping ×1.5", "damping", 0.0, None, 0)]}
    ant = {"name": "ant", "env": "AntGather", "env_steps": 10, "run_dir": "b",
           "rows": [row("initial", None, 2.0, 0.0), row("inertia ×1.3", "inertia", 1.0, -50.0)]}
    md = transfer_markdown([snake, ant], episodes=1, seed=0)
    lines = md.splitlines()
    assert "| damping ×1.5 | 0.000 ± 0.000 | n/a | – | – |" in lines
    assert "| inertia ×1.3 | – | – | 1.000 ± 0.000 | -50.0% |" in lines
    assert any(line.startswith("- no-op") and "damping ×1.5 (snake)" in line for line in lines)
