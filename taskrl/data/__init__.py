"""Replay buffers, trajectory cache and trajectory containers."""

from taskrl.data.replay import ReplayBuffer
from taskrl.data.trajectory import Trajectory, TrajectoryCache

__all__ = ["ReplayBuffer", "Trajectory", "TrajectoryCache"]
