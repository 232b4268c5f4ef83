"""Option-Critic settings (no JAX import: :class:`taskrl.config.OptionCriticConfig` inherits
them)."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class OptionCriticHyperparams:
    """Option-Critic settings (Bacon et al. 2017; synchronous n-step version as in Harb et al.
    2018's A2OC). Not in the thesis: its Option-Critic runs give no settings."""

    n_options: int = 6
    """Number of options (6, as HiPPO's skills in the comparisons)."""
    hidden: tuple[int, ...] = (64, 64)
    """Widths of each network (Q_Ω, terminations, intra-option policies), tanh."""
    gamma: float = 0.99
    """Discount γ."""
    lr: float = 7e-4
    """Adam learning rate."""
    option_epsilon: float = 0.1
    """ε of the ε-greedy policy over options on Q_Ω (Bacon et al.)."""
    termination_reg: float = 0.01
    """ξ: the termination advantage is Q_Ω(s', ω) − V_Ω(s') + ξ (Bacon et al.'s
    regulariser, favouring longer options)."""
    termination_coef: float = 1.0
    """Weight of the termination loss."""
    value_coef: float = 0.5
    """Weight of the critic's ½ squared error."""
    entropy_coef: float = 0.01
    """Weight of the intra-option policies' entropy bonus."""
    max_grad_norm: float = 1.0
    """Global gradient-norm clip."""
    n_epochs: int = 1
    """Passes over each rollout (1: plain actor-critic)."""
    n_minibatches: int = 1
    """Minibatches per pass."""
    init_log_std: float = 0.0
    """Initial log-std of every intra-option policy."""
    normalize_obs: bool = True
    """Standardise observations with a running normaliser."""
    obs_clip: float = 10.0
    """Standardised observations are clipped to ±``obs_clip``."""
