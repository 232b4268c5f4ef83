"""Multi-task SAC (thesis 001 §3.3)."""

from taskrl.agents.sac.agent import SACAgent, SACHyperparams

__all__ = ["SACAgent", "SACHyperparams"]
