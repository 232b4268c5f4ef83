"""V-MPO's options beside the thesis' network (issue 31's diagnosis): the observation normaliser,
gradient-norm clipping, the initial std, a state-independent std and a separate value torso."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from taskrl.agents.vmpo.agent import VMPOAgent, make_optimizer
from taskrl.agents.vmpo.hyperparams import VMPOHyperparams
from taskrl.agents.vmpo.losses import init_multipliers
from taskrl.agents.vmpo.networks import MIN_STD, VMPONetwork, softplus_inverse

OBS, ACT = 4, 2
MLP = (("d_model", 8), ("num_layers", 2), ("input_layer_norm", False))


def _batch(rng: np.random.Generator, b: int = 4, n: int = 5) -> dict[str, np.ndarray]:
    return {
        "obs": (3.0 + 5.0 * rng.normal(size=(b, n + 1, OBS))).astype(np.float32),
        "actions": rng.normal(size=(b, n + 1, ACT)).astype(np.float32),
        "rewards": rng.normal(size=(b, n + 1)).astype(np.float32),
        "dones": np.zeros((b, n + 1), bool), "resets": np.zeros((b, n + 1), bool),
        "task_ids": np.zeros((b, n + 1), np.int32),
    }


def test_normalised_agent_acts_and_learns_on_standardised_observations():
    """With ``normalize_obs`` the agent equals the plain agent fed (o − mean) / std, clipped,
    for acting and for the learner step; the statistics are the stored observations'."""
    rng = np.random.default_rng(0)
    net = VMPONetwork(ACT, "mlp", MLP, head_hidden=8)
    normed = VMPOAgent(OBS, ACT, net, VMPOHyperparams(normalize_obs=True, obs_clip=1.5), seed=0)
    plain = VMPOAgent(OBS, ACT, net, VMPOHyperparams(), seed=0)
    stored = (3.0 + 5.0 * rng.normal(size=(6, 7, OBS))).astype(np.float32)
    normed.observe(stored[:4])
    normed.observe(stored[4:])  # in two pieces: the same statistics as in one
    flat = stored.reshape(-1, OBS)
    np.testing.assert_allclose(normed.state.obs_norm.mean, flat.mean(0), rtol=1e-5)
    np.testing.assert_allclose(normed.state.obs_norm.var, flat.var(0), rtol=1e-4)
    assert float(normed.state.obs_norm.count) == len(flat)

    def standardise(o: np.ndarray) -> np.ndarray:
        return np.clip((o - flat.mean(0)) / np.sqrt(flat.var(0) + 1e-8), -1.5, 1.5).astype(np.float32)

    obs = stored[0]
    reset = np.zeros(len(obs), bool)
    m_normed, _ = normed.act(obs, (), reset, None, deterministic=True)
    m_plain, _ = plain.act(standardise(obs), (), reset, None, deterministic=True)
    np.testing.assert_allclose(m_normed, m_plain, rtol=1e-5, atol=1e-6)
    assert np.any(np.abs(standardise(obs)) == 1.5)  # the clip is exercised
    np.testing.assert_allclose(normed.bootstrap_value(obs, (), np.zeros(len(obs), np.int32)),
                               plain.bootstrap_value(standardise(obs), (), np.zeros(len(obs), np.int32)),
                               rtol=1e-5, atol=1e-6)
    batch = _batch(rng)
    info_n = normed.learn(batch, ())
    info_p = plain.learn({**batch, "obs": standardise(batch["obs"])}, ())
    assert info_n["loss"] == pytest.approx(info_p["loss"], rel=1e-5)
    for a, b in zip(jax.tree_util.tree_leaves(normed.state.params),
                    jax.tree_util.tree_leaves(plain.state.params), strict=True):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-5, atol=1e-6)


def test_without_normalize_obs_observe_changes_nothing():
    net = VMPONetwork(ACT, "mlp", MLP, head_hidden=8)
    ag = VMPOAgent(OBS, ACT, net, VMPOHyperparams(), seed=0)
    ag.observe(np.full((3, OBS), 7.0, np.float32))
    assert float(ag.state.obs_norm.count) == 0


def test_max_grad_norm_clips_the_network_gradient_and_not_the_multipliers():
    """Two Adam steps whose network gradient has norm 10, then ≈ 0.1: with max_grad_norm 0.5 the
    network moves as Adam on the hand-clipped gradients (×0.05, then ×1); the multipliers as
    Adam at multiplier_lr on their raw gradient of norm 100."""
    hp = VMPOHyperparams(lr=1e-2, multiplier_lr=3e-2, max_grad_norm=0.5)
    params = {"w": jnp.zeros(4)}
    mult = init_multipliers(1.0, 1.0, 1.0)
    opt = make_optimizer(hp)
    state = opt.init((params, mult))
    g_net = [{"w": jnp.array([6.0, 8.0, 0.0, 0.0])}, {"w": jnp.array([0.06, 0.08, 0.0, 1e-3])}]
    g_mult = jax.tree_util.tree_map(lambda x: jnp.full_like(x, 100.0 / np.sqrt(3)), mult)
    net_ref, mult_ref = optax.adam(1e-2), optax.adam(3e-2)
    s_net, s_mult = net_ref.init(params), mult_ref.init(mult)
    p_ref, m_ref, p, m = params, mult, params, mult
    for g, scale in zip(g_net, (0.05, 1.0), strict=True):
        upd, state = opt.update((g, g_mult), state, (p, m))
        p, m = optax.apply_updates((p, m), upd)
        clipped = jax.tree_util.tree_map(lambda x, c=scale: x * c, g)
        u_net, s_net = net_ref.update(clipped, s_net, p_ref)
        u_mult, s_mult = mult_ref.update(g_mult, s_mult, m_ref)
        p_ref, m_ref = optax.apply_updates(p_ref, u_net), optax.apply_updates(m_ref, u_mult)
    np.testing.assert_allclose(p["w"], p_ref["w"], rtol=1e-6)
    for a, b in zip(jax.tree_util.tree_leaves(m), jax.tree_util.tree_leaves(m_ref), strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-6)
    # Unclipped, the second step differs (Adam's moments remember the first gradient's size).
    plain = make_optimizer(VMPOHyperparams(lr=1e-2, multiplier_lr=3e-2))
    st = plain.init((params, mult))
    q, mq = params, mult
    for g in g_net:
        upd, st = plain.update((g, g_mult), st, (q, mq))
        q, mq = optax.apply_updates((q, mq), upd)
    assert not np.allclose(q["w"], p["w"], rtol=1e-3)


@pytest.mark.parametrize("init_std", [0.3, 1.0])
def test_state_independent_std_starts_at_init_std_in_every_state(init_std):
    offset = softplus_inverse(init_std - MIN_STD)
    assert float(jax.nn.softplus(offset)) + MIN_STD == pytest.approx(init_std, rel=1e-6)
    net = VMPONetwork(ACT, "mlp", MLP, head_hidden=8, std_offset=offset, state_dependent_std=False)
    ag = VMPOAgent(OBS, ACT, net, VMPOHyperparams(), seed=0)
    obs = np.random.default_rng(0).normal(size=(5, 3, OBS)).astype(np.float32)
    mean, std, _, _ = net.apply(ag.state.params, obs, (), np.zeros((5, 3), bool))
    np.testing.assert_allclose(std, init_std, rtol=1e-5)
    assert float(jnp.std(mean)) > 0  # the mean still depends on the state
    assert ag.state.params["params"]["raw_std"].shape == (ACT,)
    assert ag.state.params["params"]["pi_out"]["kernel"].shape[-1] == ACT


def test_state_dependent_std_offset_shifts_every_std_output():
    obs = np.random.default_rng(1).normal(size=(6, OBS)).astype(np.float32)
    base = VMPONetwork(ACT, "mlp", MLP, head_hidden=8)
    shifted = VMPONetwork(ACT, "mlp", MLP, head_hidden=8, std_offset=-1.2)
    params = base.init(jax.random.PRNGKey(0), obs[:, None], (), np.zeros((6, 1), bool))
    _, std0, _, _ = base.apply(params, obs, (), np.zeros(6, bool), method=VMPONetwork.step)
    _, std1, _, _ = shifted.apply(params, obs, (), np.zeros(6, bool), method=VMPONetwork.step)
    raw = np.log(np.expm1(np.asarray(std0) - MIN_STD))  # softplus⁻¹ of the unshifted head
    np.testing.assert_allclose(std1, jax.nn.softplus(raw - 1.2) + MIN_STD, rtol=1e-4)


def test_separate_value_torso_keeps_the_policy_and_value_gradients_apart():
    net = VMPONetwork(ACT, "mlp", MLP, head_hidden=8, separate_value_torso=True)
    obs = np.random.default_rng(2).normal(size=(3, 2, OBS)).astype(np.float32)
    resets = np.zeros((3, 2), bool)
    params = net.init(jax.random.PRNGKey(0), obs, (), resets)
    assert set(params["params"]) >= {"core", "v_core"}

    def grads(out_index: int):
        return jax.grad(lambda p: jnp.sum(net.apply(p, obs, (), resets)[out_index]))(params)["params"]

    g_mean, g_value = grads(0), grads(2)

    def norm(tree) -> float:
        return float(optax.tree.norm(tree))

    assert norm(g_mean["v_core"]) == 0 and norm(g_mean["core"]) > 0
    assert norm(g_value["core"]) == 0 and norm(g_value["v_core"]) > 0
    h = net.apply(params, obs, (), resets, method=VMPONetwork.features)
    assert h.shape == (3, 2, 16)  # both cores' features, side by side


@pytest.mark.parametrize("bad, message", [
    ({"separate_value_torso": True, "core": "gru"}, "separate_value_torso=true needs core=mlp"),
    ({"init_std": 0.0}, "init_std"),
    ({"max_grad_norm": -1.0}, "max_grad_norm"),
    ({"obs_clip": 0.0}, "obs_clip"),
])
def test_bad_option_values_are_refused_in_one_line(bad, message):
    from taskrl.config import VMPOConfig
    from taskrl.errors import TaskRLError

    with pytest.raises(TaskRLError, match=message) as err:
        VMPOConfig(env="Hopper-v5", **bad).validate()
    assert "\n" not in str(err.value)


def test_trainer_checkpoints_the_normaliser(tmp_path):
    """The running statistics are agent state: saved and restored with the checkpoint."""
    from taskrl.config import VMPOConfig
    from taskrl.trainers.vmpo import VMPOTrainer

    cfg = VMPOConfig(env="InvertedPendulum-v5", n_envs=2, segment_length=8, batch_size=2,
                     d_model=16, normalize_obs=True, init_std=0.3,
                     state_dependent_std=False, separate_value_torso=True,
                     max_grad_norm=0.5).validate()
    tr = VMPOTrainer(cfg)
    for _ in range(3):
        metrics = tr.train_loop()
    assert np.isfinite(metrics["loss"])
    norm = tr.agent.state.obs_norm
    assert float(norm.count) == 3 * 2 * 8
    arrays, meta = tr.state_arrays(), tr.state_meta()
    other = VMPOTrainer(cfg)
    other.load_state(arrays, meta)
    for a, b in zip(norm, other.agent.state.obs_norm, strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    tr.close()
    other.close()
