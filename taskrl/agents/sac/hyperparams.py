"""SAC settings (no JAX import: :class:`taskrl.config.GHConfig` inherits these fields)."""

from __future__ import annotations

from dataclasses import dataclass

from taskrl.agents.offpolicy import OffPolicyHyperparams


@dataclass(frozen=True)
class SACHyperparams(OffPolicyHyperparams):
    """SAC settings (Haarnoja et al. 2018; defaults from the Generalized Hindsight code,
    docs/originals.md) besides the shared off-policy ones."""

    init_alpha: float = 1.0
    """Initial entropy temperature α (tuned automatically towards the target entropy)."""
    target_entropy: float | None = None
    """Target entropy H̄ of the temperature loss; None = −|A| (Haarnoja et al. 2018)."""
    tanh_logdet_eps: float | None = None
    """None: the tanh squashing's log-det Σ log(1 − tanh²u) in log π exactly (written stably);
    a number ε: Σ log(1 − tanh²u + ε), as rlkit (the Generalized Hindsight code) and
    Stable-Baselines3 compute it with ε = 1e-6 — bounded, and flat once an action saturates,
    so the entropy term stops pushing saturated actions back
    (:func:`taskrl.distributions.tanh_log_det_jacobian`)."""
