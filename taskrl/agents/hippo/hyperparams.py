"""HiPPO settings (no JAX import: :class:`taskrl.config.HiPPOConfig` inherits these fields)."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class HiPPOHyperparams:
    """HiPPO settings; defaults from docs/originals.md "HiPPO" (Ant Gather) where given."""

    n_skills: int = 6
    """n: number of skills the manager chooses among (ORIGINALS: 6)."""
    p_min: int = 5
    """P_min of the time-commitment p ~ uniform{P_min..P_max} (ORIGINALS: 5)."""
    p_max: int = 15
    """P_max (ORIGINALS: 15); P_min = P_max gives a fixed p, 1 = decide every step."""
    manager_hidden: tuple[int, ...] = (32, 32)
    """Manager MLP widths, tanh (ORIGINALS)."""
    skill_hidden: tuple[int, ...] = (64, 64)
    """Skill (bilinear Gaussian) MLP widths, tanh (ORIGINALS)."""
    baseline_hidden: tuple[int, ...] = (32, 32)
    """Baseline MLP widths, tanh (ORIGINALS)."""
    latent_baseline: bool = True
    """b(s, z) (Lemma 2) when True; a state-only b(s) when False (Fig 2.4 ablation)."""
    objective: str = "hippo"
    """``hippo`` (clipped L^CLIP_HiPPO) or ``hiervpg`` (unclipped likelihood-ratio surrogate)."""
    gamma: float = 0.999
    """Discount γ (ORIGINALS, Ant Gather)."""
    gae_lambda: float = 1.0
    """GAE λ (ORIGINALS: 1)."""
    clip_eps: float = 0.1
    """Clip range ε at both levels (ORIGINALS: 0.1)."""
    lr: float = 3e-3
    """Adam learning rate (ORIGINALS: 3e-3)."""
    n_epochs: int = 10
    """Passes over each rollout (ORIGINALS: 10)."""
    n_minibatches: int = 4
    """Minibatches of env steps per epoch (not in ORIGINALS)."""
    value_coef: float = 0.5
    """Weight c_V of the baseline loss (not in ORIGINALS)."""
    train_skills: bool = True
    """Update the skill network (False: manager-only training with fixed skills)."""
    train_manager: bool = True
    """Update the manager."""
    init_log_std: float = 0.0
    """Initial skill log-std (0 ⇒ std 1, ORIGINALS)."""
    normalize_obs: bool = True
    """Standardise observations with a running normaliser (both levels and the baseline)."""
    obs_clip: float = 10.0
    """Standardised observations are clipped to ±``obs_clip``."""

    @property
    def mean_period(self) -> float:
        """p̄ = (P_min + P_max) / 2, the divisor of the manager loss."""
        return 0.5 * (self.p_min + self.p_max)
