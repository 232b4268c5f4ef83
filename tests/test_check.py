"""``taskrl check``: every registered task family passes, and each check catches what it is for."""

from __future__ import annotations

import numpy as np
import pytest

from taskrl import check
from taskrl.cli import main
from taskrl.registry import TASK_FAMILIES
from taskrl.tasks.point import PointReacher

RELABELABLE = {e.name for e in TASK_FAMILIES.entries() if e.trait("relabelable")}
FAST = [n for n in check.default_envs() if n != "ML45"]  # ML1 by its example name


@pytest.mark.parametrize("name", [  # ML10's check builds its benchmark: ≈ 18 s
    pytest.param(n, marks=pytest.mark.slow) if n == "ML10" else n for n in FAST])
def test_every_family_passes(name: str) -> None:
    results = check.check_env_name(name, steps=48)
    assert [r.check for r in results] == list(check.CHECKS)
    failed = [r for r in results if r.status == "FAIL"]
    assert not failed, failed
    status = {r.check: r.status for r in results}
    assert status["env_checker"] == status["seeded_reset"] == status["in_space"] == "ok"
    assert (status["batched_reward"] == "ok") == (name.split(":")[0] in RELABELABLE)
    if name.split(":")[0] in RELABELABLE:
        assert status["set_task"] == "ok"


@pytest.mark.slow
def test_ml45_passes() -> None:  # ~45 s to build ML45's classes
    assert not [r for r in check.check_env_name("ML45", steps=16) if r.status == "FAIL"]


def test_gymnasium_id_passes() -> None:
    assert not [r for r in check.check_env_name("InvertedPendulum-v5", steps=32)
                if r.status == "FAIL"]


class _NoisyReward(PointReacher):
    """The stepped reward drifts from the batched one."""

    def step(self, action):
        obs, r, term, trunc, info = super().step(action)
        return obs, r + 0.01, term, trunc, info


class _LaxTask(PointReacher):
    def set_task(self, z) -> None:  # accepts anything
        self._task = np.asarray(z, np.float32)


class _NanObs(PointReacher):
    def _step_state(self, action):
        obs = super()._step_state(action)
        if self._t == 5:
            obs = obs.copy()
            obs[0] = np.nan
        return obs


class _Drifting(PointReacher):
    """Reset ignores its seed: two envs reset alike give different first observations."""

    def _reset_state(self):
        obs = super()._reset_state()
        return (obs + np.random.default_rng().uniform(0, 1e-3, obs.shape)).astype(np.float32)


@pytest.mark.parametrize(("cls", "check_name"), [
    (_NoisyReward, "batched_reward"), (_LaxTask, "set_task"), (_Drifting, "seeded_reset"),
    (_NanObs, "in_space"),
])
def test_each_check_catches_a_broken_family(monkeypatch, cls, check_name) -> None:
    monkeypatch.setattr(check, "_build", lambda name: cls())
    results = {r.check: r for r in check.check_env_name("PointReacher", steps=32)}
    assert results[check_name].status == "FAIL", results[check_name]
    # and the sound families' checks it does not target still pass
    assert results["env_checker"].status == "ok" or check_name in ("in_space", "seeded_reset")


def test_cli_check_exit_codes(capsys, monkeypatch) -> None:
    assert main(["check", "PointReacher", "CueRecall", "--steps", "16"]) == 0
    out = capsys.readouterr().out
    assert "PointReacher" in out and "all " in out and "FAIL" not in out
    monkeypatch.setattr(check, "_build", lambda name: _NoisyReward())
    assert main(["check", "PointReacher", "--steps", "16"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.splitlines() == [err] and "PointReacher batched_reward" in err
    assert main(["check", "NoSuchEnv"]) == 2
    assert "is unknown" in capsys.readouterr().err
