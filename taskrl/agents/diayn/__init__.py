"""DIAYN (Eysenbach et al. 2019, "Diversity is All You Need"): the skill discriminator q(z|s)
and the intrinsic reward log q(z|s) − log p(z); the training loop is
:mod:`taskrl.trainers.diayn` (thesis 001 §2.6 pre-trains the Block skills with it)."""

from taskrl.agents.diayn.discriminator import Discriminator, DiscriminatorState

__all__ = ["Discriminator", "DiscriminatorState"]
