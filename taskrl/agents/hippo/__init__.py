"""HiPPO (thesis 001 §2.5, docs/originals.md "HiPPO"): a manager choosing among n skills for a
random time-commitment p, skills as one bilinear Gaussian network, a latent-dependent baseline
and the HiPPO / HierVPG losses."""

from taskrl.agents.hippo.commitment import CommitmentStep, TimeCommitment
from taskrl.agents.hippo.losses import (
    categorical_entropy,
    categorical_log_prob,
    hiervpg_loss,
    hippo_loss,
    likelihood_ratio_loss,
)
from taskrl.agents.hippo.networks import (
    LatentBaseline,
    Manager,
    SkillPolicy,
    baseline_features,
    bilinear_features,
)

__all__ = [
    "CommitmentStep",
    "LatentBaseline",
    "Manager",
    "SkillPolicy",
    "TimeCommitment",
    "baseline_features",
    "bilinear_features",
    "categorical_entropy",
    "categorical_log_prob",
    "hiervpg_loss",
    "hippo_loss",
    "likelihood_ratio_loss",
]
