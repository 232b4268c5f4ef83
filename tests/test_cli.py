"""CLI: listing presets and one-line errors with a non-zero exit code."""

from __future__ import annotations

import pytest

from taskrl.cli import main
from taskrl.presets import PRESETS

REQUIRED_PRESETS = [
    *(f"gh-pointtrajectory-{s}" for s in ("none", "random", "advantage", "air")),
    *(f"gh-pointreacher-{s}" for s in ("none", "random", "her", "advantage", "air")),
    "quickstart",
]


def _error(capsys, argv: list[str]) -> str:
    code = main(argv)
    err = capsys.readouterr().err.strip()
    assert code != 0
    assert len(err.splitlines()) == 1, err
    return err


def test_list_shows_every_preset_with_a_description(capsys) -> None:
    assert main(["list"]) == 0
    out = capsys.readouterr().out.splitlines()
    names = [line.split()[0] for line in out]
    assert names == list(PRESETS)
    assert set(REQUIRED_PRESETS) <= set(names)
    assert all(len(line.split()) > 2 for line in out)


def test_unknown_preset_names_the_closest_ones_in_one_short_line(capsys) -> None:
    err = _error(capsys, ["train", "gh-pointreacher-ari"])
    assert "unknown preset 'gh-pointreacher-ari'; did you mean gh-pointreacher-air" in err
    assert "taskrl list" in err and len(err.strip().splitlines()) == 1 and len(err) < 300
    err = _error(capsys, ["train", "no-such-preset"])  # nothing close: the name prefixes
    assert "unknown preset 'no-such-preset'" in err and "gh-, " in err and "ml10-" in err


def test_unknown_key_lists_valid_keys(capsys) -> None:
    err = _error(capsys, ["train", "quickstart", "learning_rate=1"])
    assert "unknown config key 'learning_rate'" in err and "lr" in err and "batch_size" in err


@pytest.mark.parametrize(
    ("override", "expected"),
    [("batch_size=abc", "not a valid int"), ("lr=fast", "not a valid float"),
     ("batch_size=1.5", "not a valid int"), ("gamma=2", "gamma must be in (0, 1]"),
     ("relabeler=best", "relabeler='best' is unknown"), ("nokeyvalue", "not key=value"),
     ("env=Nope", "env='Nope' is unknown")],
)
def test_bad_values_give_one_line_errors(capsys, override: str, expected: str) -> None:
    assert expected in _error(capsys, ["train", "quickstart", override])


def test_resume_of_a_non_run_dir(capsys, tmp_path) -> None:
    assert "not a run directory" in _error(capsys, ["resume", str(tmp_path)])


def test_report_of_empty_dir(capsys, tmp_path) -> None:
    assert "no run directories" in _error(capsys, ["report", str(tmp_path)])


def test_overrides_are_typed() -> None:
    from taskrl.config import apply_overrides
    from taskrl.presets import get_preset

    cfg = apply_overrides(get_preset("quickstart"), ["total_steps=1e4", "hidden=64,32", "lr=1e-3"])
    assert cfg.total_steps == 10_000 and cfg.hidden == (64, 32) and cfg.lr == 1e-3


def test_version_and_show(capsys) -> None:
    import yaml

    from taskrl import __version__

    with pytest.raises(SystemExit) as info:
        main(["--version"])
    assert info.value.code == 0 and capsys.readouterr().out.strip() == f"taskrl {__version__}"
    assert main(["show", "quickstart", "total_steps=1234", "lr=1e-3"]) == 0
    shown = yaml.safe_load(capsys.readouterr().out)
    assert shown["preset"] == "quickstart" and shown["total_steps"] == 1234
    assert shown["lr"] == 1e-3 and shown["env"] == "PointReacher:sparse=1"
    assert "unknown config key 'nope'" in _error(capsys, ["show", "quickstart", "nope=1"])


def test_overrides_may_follow_the_options(capsys, tmp_path) -> None:
    """`taskrl train P --run-dir D key=value ...`: the order the README uses for sweeps."""
    run_dir = tmp_path / "r"
    assert main(["train", "quickstart", "--run-dir", str(run_dir), "--no-progress",
                 "total_steps=40", "warmup_steps=20", "hidden=8,8", "eval_every=20",
                 "eval_tasks=5"]) == 0
    assert "total_steps: 40" in (run_dir / "config.yaml").read_text()
    capsys.readouterr()
    for argv, bad in ((["train", "quickstart", "--bogus"], "--bogus"), (["eval", "some_run", "x=1"], "x=1")):
        with pytest.raises(SystemExit) as info:
            main(argv)
        err = capsys.readouterr().err.strip().splitlines()
        assert info.value.code == 2 and len(err) == 1, err
        assert f"unrecognized arguments: {bad}" in err[0]
    # an evaluation without the deterministic/stochastic choice (SAC plays the mean): one line
    err = _error(capsys, ["eval", str(run_dir), "--stochastic", "--out", str(tmp_path / "e.json")])
    assert "no deterministic/stochastic choice" in err and "drop --deterministic" in err
    assert main(["eval", str(run_dir), "--out", str(tmp_path / "e.json")]) == 0
    import json

    written = json.loads((tmp_path / "e.json").read_text())
    assert written["eval_deterministic"] is None and isinstance(written["metrics"], dict)
