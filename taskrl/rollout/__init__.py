"""Samplers: the shared-memory env sampler, the one episode loop, task-family episodes."""

from taskrl.rollout.episodes import (
    EVAL_SEED,
    Episodes,
    collect_episode,
    evaluate_on_tasks,
    evaluate_with_metrics,
    run_episodes,
)
from taskrl.rollout.sampler import SharedMemorySampler
from taskrl.rollout.vector import StepResult

__all__ = ["EVAL_SEED", "Episodes", "SharedMemorySampler", "StepResult", "collect_episode",
           "evaluate_on_tasks", "evaluate_with_metrics", "run_episodes"]
