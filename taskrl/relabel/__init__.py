"""Relabelers (thesis 001, ch. 3), registered in :data:`taskrl.registry.RELABELERS`.

Built in: none, random (IU), her, max_reward, advantage, air. Each entry declares what it
needs (``needs_value``: the agent's V(s, z); ``needs_goal``: a family with a goal part;
``needs_cache``: the N most recent trajectories), so trainers never test names.
Every relabeler has ``diagnostics()`` about its last ``select`` call (plan interface 1).
"""

from __future__ import annotations

from taskrl.registry import RELABELERS
from taskrl.relabel import strategies as _strategies  # noqa: F401 - registers the built-ins
from taskrl.relabel.base import RelabelContext, Relabeler, RelabelerBase


def make_relabeler(name: str, k: int = 100, m: int = 1) -> Relabeler:
    """The relabeler ``name`` with K candidates and m relabels per trajectory."""
    return RELABELERS.make(name, k=k, m=m)


__all__ = ["RELABELERS", "RelabelContext", "Relabeler", "RelabelerBase", "make_relabeler"]
