"""PPO settings (no JAX import: :class:`taskrl.config.PPOConfig` inherits these fields)."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class PPOHyperparams:
    """PPO settings; defaults from docs/originals.md "HiPPO" (Ant Gather) where given."""

    policy_hidden: tuple[int, ...] = (256, 64)
    """Hidden widths of the Gaussian policy MLP, tanh (docs/originals.md: flat PPO policy)."""
    value_hidden: tuple[int, ...] = (32, 32)
    """Hidden widths of the value MLP, tanh (docs/originals.md gives (32, 32) for HiPPO's baseline)."""
    gamma: float = 0.999
    """Discount γ (docs/originals.md, Ant Gather)."""
    gae_lambda: float = 1.0
    """GAE λ (docs/originals.md: λ = 1)."""
    clip_eps: float = 0.1
    """Clip range ε of L^CLIP (docs/originals.md)."""
    lr: float = 3e-3
    """Adam learning rate for policy and value (docs/originals.md)."""
    adam_eps: float = 1e-8
    """ε of Adam's denominator (optax's default 1e-8; SB3 and CleanRL use 1e-5 for PPO)."""
    n_epochs: int = 10
    """Passes over each rollout (docs/originals.md)."""
    n_minibatches: int = 4
    """Minibatches per epoch (not in docs/originals.md); a remainder of the shuffled batch that
    does not fill a minibatch is left out of that epoch. Ignored when ``minibatch_size`` is
    set."""
    minibatch_size: int | None = None
    """Env steps per minibatch (SB3's ``batch_size``, 64 in its MuJoCo defaults): the epoch
    is cut into ``batch // minibatch_size`` minibatches; ``None`` = use ``n_minibatches``."""
    value_coef: float = 0.5
    """Weight c_V of the value loss in the joint loss (not in docs/originals.md)."""
    entropy_coef: float = 0.0
    """Weight c_H of the entropy bonus (not in docs/originals.md; rllab's PPO has none)."""
    value_clip: float | None = None
    """Clip range of the clipped value loss; ``None`` = plain squared error."""
    scale_advantages: bool = False
    """Also divide the centred advantages by their std (docs/originals.md: centred only)."""
    minibatch_advantage_norm: bool = False
    """Centre (and with ``scale_advantages`` scale) the advantages within each minibatch, as
    Stable-Baselines3 and CleanRL do, instead of once over the whole rollout."""
    max_grad_norm: float | None = None
    """Global gradient-norm clip; ``None`` = no clipping."""
    init_log_std: float = 0.0
    """Initial policy log-std (0 ⇒ std 1, docs/originals.md)."""
    ortho_init: bool = False
    """Orthogonal weight init as SB3 / CleanRL do (gain √2 on hidden layers, 0.01 on the
    policy mean, 1 on the value output; zero biases); False = Flax's default LeCun-normal
    init (the rllab-style originals)."""
    normalize_obs: bool = True
    """Feed observations standardised by the running normaliser to both networks."""
    obs_clip: float = 10.0
    """Standardised observations are clipped to ±``obs_clip``."""
