"""Presets for thesis 003 ("Learning to be Taught") on Meta-World: Figs 5.3, 5.5 and 5.6.

Full presets use appendix C / docs/originals.md: GTrXL with 6 layers, d_model 64, 4 heads, segment
length = memory length = 64 (75 with demonstrations), learner batch 128, replay ratio 4
(§5.1), lr 1e-4, γ 0.99, ε_η 0.01, ε_αμ 0.0075, ε_αΣ 1e-5, T_target 100, tanh-squashed mean,
LayerNorm on the observations (the GTrXL core's ``input_layer_norm``), per-task PopArt, 3
trials per episode, action repeat 2, every 5th demonstration frame; evaluation every 5e6 env
steps (Fig 5.5's caption). Budgets: 4e8 env steps on ML10, 1.5e9 on ML45 (§5.2.3) — far
beyond this 2-core machine (the thesis sampled ≈ 7000 steps/s on 2 GPUs and 24 CPU threads).
The thesis's sampler ran hundreds of envs; here ``n_envs`` = 120 (ML10) / 135 (ML45) in one
batched process, env i bound to train class i mod C (``bind_tasks``: one class's MuJoCo envs
per sampler env; the same class distribution as sampling a class per episode).

``-quick`` variants fit this machine (a run of ≈ 20 minutes): 2 layers, memory 64, segment
32, 20 envs (45 on ML45), batch 32, T_target 10 and lr 3e-4 (more learner progress per env step at a tiny
budget; the thesis's 1e-4 and T_target 100 would barely move in a few hundred learner steps),
2e5 env steps, 10 evaluation episodes per split. Language mode uses the offline MiniLM word
encoder (384-d) instead of the thesis's 50-d GloVe (``word_encoder=glove,word_encoder_path=``
in the env string switches back).
"""

from __future__ import annotations

from dataclasses import replace

from taskrl.config import VMPOConfig

FULL = VMPOConfig(
    core="gtrxl", input_layer_norm=True, core_layers=6, d_model=64, num_heads=4, memory_len=64,
    segment_length=64,
    n_envs=120, bind_tasks=True, batch_size=128, replay_ratio=4.0, t_target=100, lr=1e-4, gamma=0.99,
    eps_eta=0.01, eps_alpha_mu=0.0075, eps_alpha_sigma=1e-5, popart=True, tanh_mean=True,
    total_steps=400_000_000, eval_every=5_000_000, checkpoint_every=5_000_000,
    eval_episodes=50,
    learner_microbatches=4,  # the same update in 4 chunks: 0.94x the time (gtrxl_throughput)
)
QUICK = replace(
    FULL, core_layers=2, memory_len=64, segment_length=32, n_envs=20, batch_size=32,
    t_target=10, lr=3e-4, total_steps=200_000, eval_every=50_000, checkpoint_every=50_000,
    eval_episodes=10, learner_microbatches=1,
)

# name → (benchmark, env options, config changes, figure and description)
_VARIANTS: dict[str, tuple[str, str, dict, str]] = {
    "ml10-demo": ("ML10", "mode=demo", {}, "Fig 5.3: ML10 with demonstrations"),
    "ml10-language": ("ML10", "mode=language", {},
                      "Fig 5.3: ML10 with language instructions"),
    "ml10-rewards": ("ML10", "mode=rewards", {},
                     "Fig 5.3: ML10 rewards-only baseline (no instruction phase)"),
    "ml10-demo-no-popart": ("ML10", "mode=demo", {"popart": False},
                            "Fig 5.5: ML10 demonstrations without PopArt"),
    "ml10-demo-episode-time": ("ML10", "mode=demo,time_feature=episode", {},
                               "Fig 5.5: ML10 demonstrations, time feature over the episode"),
    "ml10-demo-prev-action": ("ML10", "mode=demo,prev_action=1", {},
                              "Fig 5.5: ML10 demonstrations, previous action observed"),
    "ml45-demo": ("ML45", "mode=demo", {}, "Fig 5.6: ML45 with demonstrations"),
    "ml45-language": ("ML45", "mode=language", {},
                      "Fig 5.6: ML45 with language instructions"),
}


def _config(base: VMPOConfig, name: str, bench: str, options: str, changes: dict,
            quick: bool) -> VMPOConfig:
    demo = "mode=demo" in options
    cfg = replace(base, preset=name, env=f"{bench}:{options},n_trials=3", **changes)
    if demo and not quick:  # appendix C: segment = memory = 75 with demonstrations
        cfg = replace(cfg, segment_length=75, memory_len=75)
    if bench == "ML45":  # 45 train classes: n_envs a multiple of them (bind_tasks)
        cfg = replace(cfg, n_envs=45 if quick else 135)
        if not quick:
            cfg = replace(cfg, total_steps=1_500_000_000)
    return cfg


def presets() -> dict[str, tuple[VMPOConfig, str]]:
    out: dict[str, tuple[VMPOConfig, str]] = {}
    for name, (bench, options, changes, desc) in _VARIANTS.items():
        full = _config(FULL, name, bench, options, changes, quick=False)
        out[name] = (full, f"{desc}; thesis settings, {full.total_steps:.2g} env steps")
        qname = f"{name}-quick"
        quick = _config(QUICK, qname, bench, options, changes, quick=True)
        out[qname] = (quick, f"{desc}; small GTrXL, {quick.total_steps:.2g} env steps (this machine)")
    return out
