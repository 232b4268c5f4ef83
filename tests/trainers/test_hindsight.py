"""The hindsight trainer (thesis 001, Algorithm 3) on the composable core: every relabeler
with both off-policy agents, gymnasium envs as one-task families, exact resume with TD3, and
one-line errors for combinations that cannot work."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from taskrl.config import GHConfig
from taskrl.errors import TaskRLError
from taskrl.registry import AGENTS, RELABELERS
from taskrl.rollout import collect_episode
from taskrl.trainers.hindsight import HindsightTrainer

TINY = GHConfig(env="PointReacher", hidden=(16, 16), n_candidates=8, cache_size=4,
                steps_per_loop=20, updates_per_loop=2, batch_size=16, replay_size=500,
                warmup_steps=20, total_steps=60, eval_every=40, checkpoint_every=40)


@pytest.mark.parametrize("agent", AGENTS.names())
@pytest.mark.parametrize("relabeler", RELABELERS.names())
def test_every_relabeler_runs_with_every_agent(agent: str, relabeler: str) -> None:
    cfg = replace(TINY, agent=agent, relabeler=relabeler).validate()
    trainer = HindsightTrainer(cfg)
    for _ in range(3):
        metrics = trainer.train_loop()
    assert np.isfinite(metrics["q_loss"])
    copies = 1 if relabeler == "none" else 1 + cfg.n_relabels
    assert len(trainer.buffer) == trainer.env_steps * copies
    # The relabeler got the agent's value exactly when it declares that it needs it.
    needs = RELABELERS.get(relabeler).trait("needs_value", False)
    assert (trainer._context().value_fn is not None) == needs
    assert np.isfinite(trainer.evaluate()["eval_return"])


def test_gymnasium_id_is_a_one_task_family_with_its_own_rewards() -> None:
    cfg = replace(TINY, env="InvertedPendulum-v5:max_episode_steps=30", relabeler="none",
                  agent="td3", steps_per_loop=30, warmup_steps=30).validate()
    trainer = HindsightTrainer(cfg)
    assert trainer.family.task_dim == 0 and trainer.family.horizon == 30
    trainer.train_loop()
    n = len(trainer.buffer)
    assert n == trainer.env_steps
    # InvertedPendulum-v5 pays 1 per step, 0 at the step it falls: the env's own rewards.
    term = trainer.buffer.terminated[:n]
    np.testing.assert_array_equal(trainer.buffer.rewards[:n], 1.0 - term)
    assert 0 < term.sum() <= trainer.episodes
    assert trainer.evaluate()["eval_return"] > 0


@pytest.mark.parametrize("override", [{"relabeler": "air"}, {"relabeler": "random"}])
def test_relabeling_a_gymnasium_env_is_a_one_line_error(override) -> None:
    with pytest.raises(TaskRLError, match="only relabeler=none"):
        replace(TINY, env="InvertedPendulum-v5", **override).validate()


@pytest.mark.parametrize(("changes", "message"), [
    ({"agent": "ddpg"}, "agent='ddpg' is unknown; valid: sac, td3"),
    ({"env": "SnakeGather"}, "no batched task reward"),
    ({"env": "NoSuchEnv-v0", "relabeler": "none"}, "is unknown"),
    ({"relabeler": "her", "env": "PointTrajectory"}, None),  # validates; fails when relabeling
])
def test_bad_combinations_are_caught_before_training(changes, message) -> None:
    cfg = replace(TINY, **changes)
    if message is None:
        trainer = HindsightTrainer(cfg.validate())
        with pytest.raises(TaskRLError, match="no goal part"):
            trainer.train_loop()
        return
    with pytest.raises(TaskRLError, match=message):
        cfg.validate()


def test_td3_resume_matches_uninterrupted_run(full_and_resumed, resumed_metrics) -> None:
    cfg = replace(TINY, agent="td3", relabeler="air", total_steps=80)
    full, resumed = full_and_resumed(cfg)
    resumed.train(progress=False)
    assert resumed_metrics(resumed.run_dir) == resumed_metrics(full.run_dir)


def test_gym_family_resume_matches_uninterrupted_run(full_and_resumed, resumed_metrics) -> None:
    """The one-task family's initial-state RNG is part of the checkpoint."""
    cfg = replace(TINY, env="InvertedPendulum-v5:max_episode_steps=20", relabeler="none",
                  steps_per_loop=20, total_steps=80)
    full, resumed = full_and_resumed(cfg)
    resumed.train(progress=False)
    assert resumed_metrics(resumed.run_dir) == resumed_metrics(full.run_dir)


# ---- evaluation tasks and relabeler diagnostics (issue 15 items 2, 3) ----------------------
def test_eval_tasks_field_sets_the_number_of_eval_tasks() -> None:
    default = HindsightTrainer(replace(TINY, relabeler="none").validate())
    np.testing.assert_array_equal(default.eval_tasks, default.family.eval_tasks())  # old runs
    assert len(default.eval_tasks) == default.family.n_eval_tasks == 25
    many = HindsightTrainer(replace(TINY, relabeler="none", eval_tasks=60).validate())
    assert many.eval_tasks.shape == (60, many.family.task_dim)
    assert len(np.unique(many.eval_tasks, axis=0)) == 60
    assert many.family.n_eval_tasks == 25  # the family's own default is left alone
    result = many.evaluate()
    assert len(result["eval_returns"]) == 60
    assert result["eval_return"] == pytest.approx(np.mean(result["eval_returns"]))
    assert many.evaluate() == result  # fixed tasks, reseeded envs


def test_fig3_4_presets_evaluate_on_500_tasks() -> None:
    from taskrl.presets import PRESETS

    names = [n for n in PRESETS if n.startswith(("gh-pointreacher", "gh-pointtrajectory"))]
    assert names and all(PRESETS[n][0].eval_tasks == 500 for n in names)


class _Diagnosing:
    """A relabeler with diagnostics (plan 4 interface 1)."""

    name = "fake"

    def __init__(self) -> None:
        self.calls = 0

    def select(self, trajectories, ctx):
        self.calls += 1
        return [[] for _ in trajectories]

    def diagnostics(self) -> dict[str, float]:
        return {"own_task_share": 0.25 * self.calls, "broken": float("nan")}


def test_relabeler_diagnostics_are_logged_as_relabel_metrics() -> None:
    trainer = HindsightTrainer(replace(TINY, relabeler="none").validate())
    trainer.relabeler = _Diagnosing()
    metrics = trainer.train_loop()
    assert metrics["relabel/own_task_share"] == 0.25
    assert "relabel/broken" not in metrics  # a non-finite diagnostic never stops a run
    assert trainer.train_loop()["relabel/own_task_share"] == 0.5


@pytest.mark.parametrize("own", [False, True])
def test_own_candidate_decides_whether_the_own_z_is_among_the_candidates(own: bool) -> None:
    """GHConfig.own_candidate reaches the relabeler: off (the default, thesis 001 Algorithm 4
    line 2) every candidate is drawn from T; on (the original code) the own z comes first."""
    assert GHConfig().own_candidate is False
    cfg = replace(TINY, relabeler="max_reward", own_candidate=own).validate()
    trainer = HindsightTrainer(cfg)
    seen = []
    select = trainer.relabeler.select

    def spy(trajectories, ctx):
        seen.append(ctx.own_candidate)
        return select(trajectories, ctx)

    trainer.relabeler.select = spy
    trainer.train_loop()
    assert seen == [own]
    trainer.relabeler.m = cfg.n_candidates  # return every candidate: is the own z among them?
    traj, _ = collect_episode(trainer.family, trainer.agent, trainer.next_task(), trainer.rng)
    chosen = select([traj], trainer._context())[0]
    has_own = any(np.array_equal(z, traj.z.astype(np.float32)) for z in chosen)
    assert has_own == own


@pytest.mark.parametrize("once", [False, True])
def test_store_own_once_stores_a_trajectory_relabeled_to_its_own_task_once(once: bool) -> None:
    """With one candidate, the own z (own_candidate), every relabeled copy has the own task:
    stored again by default (thesis 001 Algorithm 3), left out with store_own_once (the original
    code's add_path)."""
    cfg = replace(TINY, relabeler="max_reward", own_candidate=True, n_candidates=1,
                  store_own_once=once).validate()
    trainer = HindsightTrainer(cfg)
    metrics = trainer.train_loop()
    assert metrics["relabel/own_task_share"] == 1.0
    assert len(trainer.buffer) == trainer.env_steps * (1 if once else 2)
