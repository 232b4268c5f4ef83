"""Relabelers: none, random (IU), her, max_reward, advantage, air (thesis 001, ch. 3)."""

from __future__ import annotations

from taskrl.errors import TaskRLError
from taskrl.relabel.base import RelabelContext, Relabeler
from taskrl.relabel.strategies import (
    AdvantageRelabel,
    AIRRelabel,
    HERRelabel,
    MaxRewardRelabel,
    NoRelabel,
    RandomRelabel,
)

RELABELERS = ("none", "random", "her", "max_reward", "advantage", "air")


def make_relabeler(name: str, k: int = 100, m: int = 1) -> Relabeler:
    """Build a relabeler by name with K candidates and m relabels per trajectory."""
    if name == "none":
        return NoRelabel()
    if name == "random":
        return RandomRelabel(m=m)
    if name == "her":
        return HERRelabel(m=m)
    if name == "max_reward":
        return MaxRewardRelabel(k=k, m=m)
    if name == "advantage":
        return AdvantageRelabel(k=k, m=m)
    if name == "air":
        return AIRRelabel(k=k, m=m)
    raise TaskRLError(f"unknown relabeler {name!r}; valid: {', '.join(RELABELERS)}")


__all__ = ["RELABELERS", "RelabelContext", "Relabeler", "make_relabeler"]
