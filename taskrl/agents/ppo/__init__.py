"""PPO (Schulman et al. 2017), the flat baseline of HiPPO (thesis 001 §2.5, docs/originals.md)."""

from taskrl.agents.ppo.agent import PPOAgent, PPOHyperparams

__all__ = ["PPOAgent", "PPOHyperparams"]
