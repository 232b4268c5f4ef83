"""HIRO (Nachum et al. 2018, "Data-Efficient Hierarchical Reinforcement Learning"), the thesis
001 §2.6 comparison (Fig 2.5, 2.7): goal transition, off-policy goal correction and the
transition buffers; the loop (two off-policy agents of :mod:`taskrl.agents.offpolicy`) is
:mod:`taskrl.trainers.hiro`."""

from taskrl.agents.hiro.correction import (
    RingBuffer,
    goal_candidates,
    goal_transition,
    segment_log_likelihood,
)

__all__ = ["RingBuffer", "goal_candidates", "goal_transition", "segment_log_likelihood"]
