"""V-MPO settings (no JAX import: :class:`taskrl.config.VMPOConfig` inherits these fields)."""

from __future__ import annotations

from dataclasses import dataclass

EPS_ETA = 0.01
EPS_ALPHA_MU = 0.0075
EPS_ALPHA_SIGMA = 1e-5


@dataclass(frozen=True)
class VMPOHyperparams:
    """V-MPO settings; defaults from thesis 003 appendix B (common) and B.1 (Gym, Song et al.
    2019), which the Meta-World presets override with appendix C's."""

    lr: float = 1e-4
    """Adam learning rate of the network weights θ, φ (appendix B); also of the Lagrange
    multipliers unless ``multiplier_lr`` is set."""
    multiplier_lr: float | None = None
    """Adam learning rate of the raw Lagrange multipliers η, α_μ, α_Σ (a second Adam); ``None``
    = one Adam at ``lr`` for everything (thesis 003 Algorithm 1, line 7: one gradient step on
    (φ, θ, η, α_μ, α_Σ)). At lr 1e-4 a multiplier moves ≈ 1e-4 per learner step, so in a run
    of a few hundred learner steps η stays near its initial value."""
    gamma: float = 0.99
    """Agent discount γ of the n-step returns, thesis 003 Eq. 2.13 (appendix B)."""
    t_target: int = 100
    """Learner steps between copies θ_old ← θ of the acting / target policy (appendix B)."""
    batch_size: int = 64
    """B: segments per learner batch (appendix B.1, Gym; appendix C, Meta-World: 128)."""
    learner_microbatches: int = 1
    """k: the learner runs the memory core over the batch in k micro-batches of B / k segments
    (forward without gradient, the loss on the whole batch, then each chunk's forward recomputed
    and pulled back; :mod:`taskrl.nets.microbatch`). The same update as k = 1 up to float
    summation order; on CPU a GTrXL learner step is faster with smaller chunks
    (``benchmarks/gtrxl_throughput.py``). B must divide by k."""
    segment_length: int = 40
    """n: transitions per segment, the unroll length (appendix B.1, Gym; appendix C: 64, 75
    with demonstrations)."""
    eta_init: float = 1.0
    """Initial temperature η (appendix B)."""
    alpha_mu_init: float = 1.0
    """Initial mean-KL multiplier α_μ (appendix B)."""
    alpha_sigma_init: float = 1.0
    """Initial covariance-KL multiplier α_Σ (appendix B)."""
    eps_eta: float = EPS_ETA
    """Temperature bound ε_η of thesis 003 Eq. 2.8 (appendix B; the original Learning-to-be-Taught code used 0.1)."""
    eps_alpha_mu: float = EPS_ALPHA_MU
    """Mean-KL bound ε_αμ of thesis 003 Eq. 2.11 (appendix B)."""
    eps_alpha_sigma: float = EPS_ALPHA_SIGMA
    """Covariance-KL bound ε_αΣ of thesis 003 Eq. 2.11 (appendix B)."""
    top_fraction: float = 0.5
    """Share of the batch with the highest advantages kept by the E-step, D̃ of thesis 003 Eq. 2.6-2.8."""
    gae_lambda: float | None = None
    """``None``: targets and advantages from the n-step returns of thesis 003 Eq. 2.13 (the
    thesis' setting; the horizon shrinks from n steps to 1 along each segment). A number λ in
    [0, 1]: GAE(λ) (Schulman et al. 2016) within each segment, bootstrapped at its end, targets
    G^λ = A^GAE + V, as Stoix's V-MPO does (λ = 0.95); λ = 1 gives the n-step returns."""
    per_dim_kl: bool = False
    """Constrain the mean and covariance KLs per action dimension, each dimension with its own
    multipliers α_μ,i and α_Σ,i and the bound ε_αμ / ε_αΣ per dimension (acme's MPO
    ``per_dim_constraining``); False: one KL summed over dimensions per bound (thesis 003
    Eq. 2.9-2.11)."""
    normalize_obs: bool = False
    """Feed observations standardised by a running mean / variance (:mod:`taskrl.nets.normalizer`,
    updated with every segment the sampler stores; PPO's ``normalize_obs``) to the network, for
    acting and learning alike. Not in the thesis (appendix B.1 feeds the raw state); off in its
    presets."""
    obs_clip: float = 10.0
    """Standardised observations are clipped to ±``obs_clip`` (with ``normalize_obs``)."""
    max_grad_norm: float | None = None
    """Clip the network's gradient to this global norm before Adam (Stoix's V-MPO: 0.5); the
    multipliers' gradients are not clipped. ``None``: no clipping (the thesis)."""
    init_std: float | None = None
    """The policy std at initialisation: an offset in the std head's softplus so that zero
    pre-activations give this std (acme's MPO heads start σ near 0.3). ``None``: the head's own
    start, softplus(0) ≈ 0.69."""
    state_dependent_std: bool = True
    """The std is an output of the policy head (thesis 003 App. B). False: one learned std per
    action dimension, the same in every state (PPO's parameterisation), so KL_Σ measures only
    changes of the std itself."""
    separate_value_torso: bool = False
    """The value head reads its own copy of the MLP core instead of sharing the policy's (PPO's
    separate networks); ``core=mlp`` only. False: one shared core (thesis 003 App. B)."""
    replay_ratio: float = 1.0
    """Segments sampled per segment added to the FIFO replay, thesis 003 Algorithm 2; 1.0 is plain
    V-MPO (thesis 003 Algorithm 1); §5.1 chose 4 for all later experiments (the Meta-World presets)."""
    popart: bool = True
    """Per-task PopArt value normalisation (thesis 003 §2.4, one value output per task).
    False is the thesis 003 Fig 5.5 ablation: one shared value output, statistics frozen at μ = 0, σ = 1
    (raw returns and raw advantages)."""
    popart_beta: float = 1e-4
    """Step size β of the per-task PopArt statistics, thesis 003 Eq. 2.22 (docs/originals.md)."""
