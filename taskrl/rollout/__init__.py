"""Samplers: episode collection and batched deterministic evaluation."""

from taskrl.rollout.episodes import collect_episode, evaluate_on_tasks

__all__ = ["collect_episode", "evaluate_on_tasks"]
