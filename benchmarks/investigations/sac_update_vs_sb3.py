"""taskrl's SAC update against Stable-Baselines3's on the same weights, batches and noise.

Issue 9: taskrl's SAC ends at 0.87 of SB3's return on HalfCheetah-v5 at 100k steps. This check
puts the two update rules side by side. SB3's ``SAC("MlpPolicy")`` is built with the settings
:mod:`parity` maps from ``sac-halfcheetah``; its initial actor, critics and target critics
are copied into taskrl's :class:`~taskrl.agents.sac.agent.SACAgent`; both then take
``--updates`` gradient steps on the same batches (transitions of HalfCheetah-v5 under random
actions) with the same reparameterisation noise: taskrl's noise is drawn from its own keys and
fed to SB3 in place of ``torch``'s draws (SB3 samples the current-state actions first, then the
next-state ones).

Known differences, which the numbers show the size of:

- SB3 computes the actor loss against the critic *after* this step's critic update; taskrl
  (as rlkit, the Generalized Hindsight code) computes every loss before any step.
- SB3's log π uses log(1 − tanh²u + 1e-6) (so does rlkit); taskrl's default is the exact
  log-det (``tanh_logdet_eps=None``). ``--logdet-eps 1e-6`` runs taskrl with SB3's form.
- SB3's critic loss is ½ Σ_i MSE, taskrl's Σ_i MSE: Adam makes the steps equal up to its ε.

Reported per network: ‖θ_taskrl − θ_SB3‖ / ‖θ_SB3 − θ_0‖ (L2 over its parameters: the
disagreement as a fraction of the update), the share of parameters the two moved in opposite
directions, and the temperatures.

    python benchmarks/investigations/sac_update_vs_sb3.py --logdet-eps 1e-6 --name sac_update_vs_sb3_eps
    python benchmarks/investigations/sac_update_vs_sb3.py                         # taskrl exact log-det
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from _results import write_results

PRESET = "sac-halfcheetah"


def random_transitions(env_id: str, n: int, seed: int) -> dict[str, np.ndarray]:
    """``n`` transitions of ``env_id`` under uniform random actions (``terminated`` only:
    time limits are not terminal, as both libraries store them)."""
    import gymnasium as gym

    env = gym.make(env_id)
    env.action_space.seed(seed)
    obs, _ = env.reset(seed=seed)
    rows: dict[str, list] = {k: [] for k in ("obs", "actions", "rewards", "next_obs",
                                             "terminated")}
    for _ in range(n):
        a = env.action_space.sample()
        nxt, r, term, trunc, _ = env.step(a)
        for k, v in zip(rows, (obs, a, r, nxt, term), strict=True):
            rows[k].append(v)
        obs = env.reset()[0] if term or trunc else nxt
    env.close()
    return {k: np.asarray(v, np.float32) for k, v in rows.items()}


def _dense(layer: Any) -> dict:
    import jax.numpy as jnp

    return {"kernel": jnp.asarray(layer.weight.detach().numpy().T),
            "bias": jnp.asarray(layer.bias.detach().numpy())}


def sb3_to_taskrl(model: Any) -> tuple[dict, dict, dict]:
    """SB3's actor, critic and target critic as taskrl's Flax param trees (the policy's last
    layer is [mean, log-std] in one Dense; SB3 has two heads)."""
    import jax.numpy as jnp

    actor = model.actor
    lat = actor.latent_pi
    head = {"kernel": jnp.concatenate([_dense(actor.mu)["kernel"],
                                       _dense(actor.log_std)["kernel"]], axis=1),
            "bias": jnp.concatenate([_dense(actor.mu)["bias"], _dense(actor.log_std)["bias"]])}
    pi = {"params": {"MLP_0": {"Dense_0": _dense(lat[0]), "Dense_1": _dense(lat[2]),
                               "Dense_2": head}}}

    def critic(c: Any) -> dict:
        return {"params": {f"MLP_{i}": {"Dense_0": _dense(q[0]), "Dense_1": _dense(q[2]),
                                        "Dense_2": _dense(q[4])}
                           for i, q in enumerate(c.q_networks)}}

    return pi, critic(model.critic), critic(model.critic_target)


def _flat(tree: dict, prefix: str = "") -> dict[str, np.ndarray]:
    out = {}
    for k, v in tree.items():
        if isinstance(v, dict):
            out.update(_flat(v, f"{prefix}{k}/"))
        else:
            out[prefix + k] = np.asarray(v)
    return out


def _rel_diff(ours: dict, theirs: dict, before: dict) -> dict[str, float | None]:
    """Per network, over all its parameters: ‖θ_ours − θ_SB3‖ / ‖θ_SB3 − θ_0‖ (L2; Adam's
    first steps are ±lr wherever the gradient is not tiny, so a max-abs ratio would only flag
    the parameters whose gradient is float noise) and the max-abs numbers."""
    a, b, c = _flat(ours), _flat(theirs), _flat(before)
    d = np.concatenate([(a[k] - b[k]).ravel() for k in b])
    ch = np.concatenate([(b[k] - c[k]).ravel() for k in b])
    norm = float(np.linalg.norm(ch))
    return {"l2_diff_over_change": float(np.linalg.norm(d)) / norm if norm > 0 else None,
            "max_abs_diff": float(np.max(np.abs(d))), "max_abs_change_sb3": float(
                np.max(np.abs(ch))),
            "share_moved_other_way": float(np.mean(np.sign(a_ch) != np.sign(ch))) if (
                a_ch := np.concatenate([(a[k] - c[k]).ravel() for k in b])).size else None}


def compare(updates: int, logdet_eps: float | None, seed: int, batch_size: int = 256
            ) -> dict[str, Any]:
    import jax
    import torch
    from parity import sb3_constructor_kwargs, sb3_settings
    from stable_baselines3 import SAC
    from stable_baselines3.common import distributions as sb3_dist
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.logger import configure
    from stable_baselines3.common.type_aliases import ReplayBufferSamples

    from taskrl.agents.sac.agent import SACAgent, SACHyperparams
    from taskrl.config import apply_overrides, section
    from taskrl.presets import get_preset

    torch.set_num_threads(1)
    cfg = get_preset(PRESET)
    if logdet_eps is not None:
        cfg = apply_overrides(cfg, [f"tanh_logdet_eps={logdet_eps}"])
    kw, pk = sb3_constructor_kwargs(sb3_settings("sac", cfg)[0])
    model = SAC("MlpPolicy", make_vec_env(cfg.env, n_envs=1, seed=seed), seed=seed,
                device="cpu", policy_kwargs=pk, verbose=0, **kw)
    model.set_logger(configure(None, []))
    obs_dim = model.observation_space.shape[0]
    act_dim = model.action_space.shape[0]
    agent = SACAgent(obs_dim, act_dim, 0, section(cfg, SACHyperparams), seed=seed)
    pi, q, q_targ = sb3_to_taskrl(model)
    agent.state = agent.state._replace(
        actor=pi, critic=q, target_critic=q_targ, actor_opt=agent.opt.init(pi),
        critic_opt=agent.opt.init(q))
    before = (pi, q, q_targ)

    data = random_transitions(cfg.env, updates * batch_size, seed)
    batches = {k: v.reshape(updates, batch_size, *v.shape[1:]) for k, v in data.items()}
    batches["tasks"] = np.zeros((updates, batch_size, 0), np.float32)

    # taskrl's noise, in the order SB3 draws it: per step the current-state sample (taskrl's
    # k_new), then the next-state one (k_next); SACAgent._update_one splits its key so.
    noise, key = [], agent.state.key
    for _ in range(updates):
        key, k_next, k_new = jax.random.split(key, 3)
        noise += [np.asarray(jax.random.normal(k, (batch_size, act_dim))) for k in (k_new,
                                                                                   k_next)]
    queue = iter(noise)
    orig_sample = sb3_dist.DiagGaussianDistribution.sample

    def fed_sample(self: Any) -> Any:
        eps = torch.as_tensor(np.array(next(queue)))
        return self.distribution.mean + self.distribution.stddev * eps

    step = iter(range(updates))

    def fixed_batch(*_: Any, **__: Any) -> Any:
        i = next(step)
        t = {k: torch.as_tensor(v[i]) for k, v in batches.items()}
        return ReplayBufferSamples(t["obs"], t["actions"], t["next_obs"],
                                   t["terminated"][:, None], t["rewards"][:, None], None)

    model.replay_buffer.sample = fixed_batch
    sb3_dist.DiagGaussianDistribution.sample = fed_sample
    try:
        model.train(gradient_steps=updates, batch_size=batch_size)
    finally:
        sb3_dist.DiagGaussianDistribution.sample = orig_sample
    agent.update_many(batches)
    theirs = sb3_to_taskrl(model)
    s = agent.state
    return {
        "preset": PRESET, "env": cfg.env, "updates": updates, "batch_size": batch_size,
        "seed": seed, "taskrl_tanh_logdet_eps": logdet_eps,
        "actor": _rel_diff(s.actor, theirs[0], before[0]),
        "critic": _rel_diff(s.critic, theirs[1], before[1]),
        "target_critic": _rel_diff(s.target_critic, theirs[2], before[2]),
        "alpha_taskrl": float(np.exp(np.asarray(s.log_alpha))),
        "alpha_sb3": float(torch.exp(model.log_ent_coef).item()),
    }


def markdown(res: dict[str, Any]) -> str:
    eps = res["taskrl_tanh_logdet_eps"]
    lines = [(f"`{res['preset']}` ({res['env']}), {res['updates']} updates of batch "
             f"{res['batch_size']}, seed {res['seed']}, taskrl log-det "
             f"{'exact' if eps is None else f'with eps {eps:g}'}; α after: taskrl "
             f"{res['alpha_taskrl']:.6f}, SB3 {res['alpha_sb3']:.6f}."), "",
             ("| network | ‖taskrl − SB3‖ / ‖SB3's change‖ | share of parameters moved the other "
             "way | max abs change (SB3) | max abs taskrl − SB3 |"), "|---|---|---|---|---|"]
    for k in ("actor", "critic", "target_critic"):
        v = res[k]
        r = v["l2_diff_over_change"]
        lines.append(f"| {k} | {'—' if r is None else f'{r:.2e}'} | "
                     f"{v['share_moved_other_way']:.4f} | {v['max_abs_change_sb3']:.3e} | "
                     f"{v['max_abs_diff']:.3e} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--updates", type=int, default=10)
    p.add_argument("--logdet-eps", type=float, default=None)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--name", default="sac_update_vs_sb3")
    args = p.parse_args(argv)
    res = compare(args.updates, args.logdet_eps, args.seed)
    write_results(args.name, res, markdown(res))
    print(markdown(res))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
