"""HiPPO (thesis 001 §2.5, docs/originals.md "HiPPO"): the time-commitment schedule, the bilinear
skill input, the unbiasedness of the latent-dependent baseline (Lemma 2), the HiPPO loss on a
hand-computed batch and HierVPG = HiPPO in gradient at ratio 1."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from taskrl.agents.hippo import (
    LatentBaseline,
    Manager,
    SkillPolicy,
    TimeCommitment,
    baseline_features,
    bilinear_features,
    categorical_log_prob,
    hiervpg_loss,
    hippo_loss,
)
from taskrl.agents.state import jit_init
from taskrl.distributions import gaussian_log_prob


# ---- time commitment ---------------------------------------------------------------------
def run_schedule(tc: TimeCommitment, n_steps: int):
    steps = [tc.step() for _ in range(n_steps)]
    return (np.stack([s.decision for s in steps]), np.stack([s.time_remaining for s in steps]),
            np.stack([s.period for s in steps]))


def test_periods_uniform_and_decisions_every_p_steps():
    """Every decision draws p ~ uniform{5..15} (Ant Gather's range) and the next decision
    comes exactly p steps later.

    Tolerance: with n decisions, each of the K = 11 empirical frequencies has standard error
    sqrt(q(1 − q)/n), q = 1/11; we require every one within 5 standard errors (a false alarm
    has probability < 11 · 6e-7) — here n ≈ 400 · 1000 / 10 = 4e4 gives ±0.0072 around 0.0909 —
    and also a χ² statistic below its 99.9 % quantile for 10 degrees of freedom (29.6)."""
    p_min, p_max, n_envs, n_steps = 5, 15, 400, 1000
    tc = TimeCommitment(n_envs, p_min, p_max, np.random.default_rng(0))
    decision, _, period = run_schedule(tc, n_steps)
    assert decision[0].all()
    drawn = period[decision]
    n = drawn.size
    assert n > 3.5e4
    values = np.arange(p_min, p_max + 1)
    counts = np.array([(drawn == v).sum() for v in values])
    assert counts.sum() == n  # nothing drawn outside [P_min, P_max]
    q = 1.0 / values.size
    se = np.sqrt(q * (1 - q) / n)
    assert np.all(np.abs(counts / n - q) < 5 * se)
    chi2 = np.sum((counts - n * q) ** 2 / (n * q))
    assert chi2 < 29.6
    for env in range(0, n_envs, 37):  # the gaps between decisions are the drawn periods
        t_dec = np.flatnonzero(decision[:, env])
        np.testing.assert_array_equal(np.diff(t_dec), period[t_dec[:-1], env])
        # between decisions the period is constant
        seg = np.repeat(period[t_dec, env], np.diff(np.append(t_dec, n_steps)))
        np.testing.assert_array_equal(seg, period[:, env])


@pytest.mark.parametrize("p", [1, 3])
def test_fixed_period(p):
    tc = TimeCommitment(4, p, p, np.random.default_rng(1))
    decision, tr, period = run_schedule(tc, 12)
    expected = (np.arange(12) % p == 0)[:, None].repeat(4, axis=1)
    np.testing.assert_array_equal(decision, expected)
    assert (period == p).all()
    if p == 1:
        assert decision.all() and np.allclose(tr, 1.0)
    assert tc.mean_period == p


def test_time_remaining_hand_example():
    """P_max = 4: a commitment of p steps reads (p − count)/4 for count = 0..p−1; fixed p = 3
    (P_max = 3) reads 1, 2/3, 1/3, 1, …"""
    _, tr, _ = run_schedule(TimeCommitment(1, 3, 3, np.random.default_rng(0)), 6)
    np.testing.assert_allclose(tr[:, 0], [1, 2 / 3, 1 / 3, 1, 2 / 3, 1 / 3], rtol=1e-6)

    tc = TimeCommitment(1, 2, 4, np.random.default_rng(3))
    decision, tr, period = run_schedule(tc, 60)
    hand = {2: [2 / 4, 1 / 4], 3: [3 / 4, 2 / 4, 1 / 4], 4: [4 / 4, 3 / 4, 2 / 4, 1 / 4]}
    expected = np.concatenate([hand[int(p)] for p in period[decision[:, 0], 0]])[:60]
    np.testing.assert_allclose(tr[:, 0], expected, rtol=1e-6)
    assert {2, 3, 4} <= set(period[:, 0].tolist())  # the example exercises every period


def test_reset_forces_decision_and_checkpoint_roundtrip():
    tc = TimeCommitment(3, 5, 5, np.random.default_rng(0))
    tc.step()
    tc.step()
    tc.reset(np.array([False, True, False]))
    s = tc.step()
    np.testing.assert_array_equal(s.decision, [False, True, False])
    np.testing.assert_allclose(s.time_remaining, [3 / 5, 1.0, 3 / 5])

    rng = np.random.default_rng(7)
    a = TimeCommitment(8, 2, 9, rng)
    run_schedule(a, 13)
    arrays, rng_state = a.state_arrays(), rng.bit_generator.state
    ref = run_schedule(a, 20)
    rng2 = np.random.default_rng()
    rng2.bit_generator.state = rng_state
    b = TimeCommitment(8, 2, 9, rng2)
    b.load_state_arrays(arrays)
    for x, y in zip(ref, run_schedule(b, 20), strict=True):
        np.testing.assert_array_equal(x, y)
    with pytest.raises(ValueError):
        TimeCommitment(2, 3, 2, rng)


# ---- networks ------------------------------------------------------------------------------
def test_bilinear_layout_hand_example():
    """vec(o ⊗ z) is row-major over o[:, None] * z[None, :]: entry i·n + j = o_i z_j."""
    o = jnp.array([1.0, 2.0])
    z = jnp.array([0.0, 1.0, 0.0])
    np.testing.assert_array_equal(
        bilinear_features(o, z), [1, 2, 0, 1, 0, 0, 1, 0, 0, 2, 0]
    )
    np.testing.assert_array_equal(
        baseline_features(o, z), [0, 1, 0, 0, 2, 0, 1, 2, 0, 1, 0]
    )
    # a non-one-hot z shows the i·n + j order unambiguously
    np.testing.assert_array_equal(
        bilinear_features(jnp.array([2.0, 3.0]), jnp.array([5.0, 7.0]))[4:], [10, 14, 15, 21]
    )
    # batched, broadcasting a single z over a batch of o
    batch = bilinear_features(jnp.ones((4, 2)), z)
    assert batch.shape == (4, 11)
    np.testing.assert_array_equal(batch[2], [1, 1, 0, 1, 0, 0, 1, 0, 0, 1, 0])


def test_network_shapes_and_inputs():
    n_skills, d_full, d_robot, act_dim = 6, 7, 5, 3
    key = jax.random.PRNGKey(0)
    obs, robot = jnp.ones((10, d_full)), jnp.ones((10, d_robot))
    tr = jnp.full((10,), 0.5)
    z = jax.nn.one_hot(jnp.arange(10) % n_skills, n_skills)

    manager = Manager(n_skills)
    mp = jit_init(manager.init)(key, obs, tr)
    assert jax.jit(manager.apply)(mp, obs, tr).shape == (10, n_skills)
    assert mp["params"]["MLP_0"]["Dense_0"]["kernel"].shape == (d_full + 1, 32)

    skill = SkillPolicy(act_dim)
    sp = jit_init(skill.init)(key, robot, tr, z)
    skill_apply = jax.jit(skill.apply)
    mean, log_std = skill_apply(sp, robot, tr, z)
    assert mean.shape == log_std.shape == (10, act_dim)
    np.testing.assert_array_equal(log_std, 0.0)  # initial std 1, state-independent
    gp = sp["params"]["GaussianPolicy_0"]
    d_o = d_robot + 1  # robot obs + time remaining
    assert gp["MLP_0"]["Dense_0"]["kernel"].shape == (d_o + n_skills + d_o * n_skills, 64)
    assert gp["MLP_0"]["Dense_1"]["kernel"].shape == (64, 64)
    assert gp["log_std"].shape == (act_dim,)
    # the skill network is one network: changing z changes the mean
    z2 = jax.nn.one_hot((jnp.arange(10) + 1) % n_skills, n_skills)
    assert not np.allclose(mean, skill_apply(sp, robot, tr, z2)[0])

    base = LatentBaseline()
    bp = jit_init(base.init)(key, obs, z)
    assert jax.jit(base.apply)(bp, obs, z).shape == (10,)
    k = bp["params"]["ValueNet_0"]["MLP_0"]["Dense_0"]["kernel"]
    assert k.shape == (d_full * n_skills + d_full + n_skills, 32)


# ---- Lemma 2: the latent-dependent baseline is unbiased -------------------------------------
def test_latent_baseline_unbiased_monte_carlo():
    """E_{a ~ π_l(·|s,z)}[∇_θ log π_l(a|s,z) b(s,z)] = 0 for a baseline depending on z.

    Fixed state s; z drawn uniformly over the skills; b(s, z) from a LatentBaseline plus
    5·index(z) (so it clearly depends on z). Over M samples, every parameter's mean of the
    per-sample term must be within 4.5 standard errors of 0 (≈ 700 parameters, each |t|
    approximately N(0, 1): a false alarm has probability < 700 · 7e-6 ≈ 0.5 %; seeded). As a
    control, the action-dependent b = 5·a₀ is detected as biased (|t| > 10 somewhere)."""
    n_skills, d_robot, act_dim, m = 4, 3, 2, 20000
    key = jax.random.PRNGKey(0)
    k_b, k_z, k_a, k_init, k_o = jax.random.split(key, 5)
    skill = SkillPolicy(act_dim, hidden=(16, 16))
    robot = jax.random.normal(k_o, (d_robot,))
    tr = jnp.asarray(0.6)
    params = jit_init(skill.init)(k_init, robot, tr, jnp.zeros(n_skills))
    z_idx = jax.random.randint(k_z, (m,), 0, n_skills)
    z = jax.nn.one_hot(z_idx, n_skills)
    base = LatentBaseline()
    bp = jit_init(base.init)(k_b, robot, z[0])
    b = jax.jit(base.apply)(bp, jnp.broadcast_to(robot, (m, d_robot)), z) + 5.0 * z_idx
    assert float(jnp.std(b)) > 1.0

    mean, log_std = jax.jit(skill.apply)(params, robot, tr, z)
    actions = mean + jnp.exp(log_std) * jax.random.normal(k_a, mean.shape)

    def term(p, a, zz, bb):
        mu, ls = skill.apply(p, robot, tr, zz)
        return gaussian_log_prob(a, mu, ls) * bb

    @jax.jit
    def t_statistics(bb):  # per parameter: mean of the M per-sample terms / its std error
        grads = jax.vmap(jax.grad(term), in_axes=(None, 0, 0, 0))(params, actions, z, bb)
        flat = jnp.concatenate(
            [g.reshape(m, -1) for g in jax.tree_util.tree_leaves(grads)], axis=1
        )
        return jnp.mean(flat, 0) / (jnp.std(flat, 0) / np.sqrt(m) + 1e-12)

    t = t_statistics(b)
    assert t.shape[0] > 500
    assert float(jnp.max(jnp.abs(t))) < 4.5

    t_c = t_statistics(5.0 * actions[:, 0])
    assert float(jnp.max(jnp.abs(t_c))) > 10.0


# ---- HiPPO loss -----------------------------------------------------------------------------
EPS = 0.2
SKILL_RATIO = np.array([1.5, 0.5, 1.0, 1.1], np.float32)
SKILL_ADV = np.array([1.0, 1.0, -2.0, 0.5], np.float32)
MAN_RATIO = np.array([2.0, 5.0, 0.1, 0.7], np.float32)  # steps 1, 2: no decision, ignored
MAN_ADV = np.array([-1.0, 100.0, -100.0, 3.0], np.float32)
DECISION = np.array([True, False, False, True])
MEAN_PERIOD = 2.5
VALUES = np.array([1.0, 2.0, 3.0, 4.0], np.float32)
TARGETS = np.full(4, 2.0, np.float32)


def test_hippo_loss_hand_computed():
    """Skill: min{wA, clip(w)A} = 1.2, 0.5, −2, 0.55 → mean 0.0625. Manager (steps 0, 3):
    min{−2, −1.2} = −2 and min{2.1, 2.4} = 2.1 → mean 0.05, ÷ p̄ = 2.5 → 0.02. Baseline:
    ½ mean(1, 0, 1, 4) = 0.75, × c_V = 0.5. Loss = −0.0625 − 0.02 + 0.375 = 0.2925."""
    old_l = np.log(np.array([0.3, 0.2, 0.1, 0.4], np.float32))
    old_h = np.log(np.array([0.25, 0.5, 0.5, 0.2], np.float32))
    loss, info = hippo_loss(
        jnp.asarray(old_l + np.log(SKILL_RATIO)), old_l, SKILL_ADV,
        jnp.asarray(old_h + np.log(MAN_RATIO)), old_h, MAN_ADV, DECISION, MEAN_PERIOD, EPS,
        values=VALUES, old_values=VALUES, targets=TARGETS, value_coef=0.5,
    )
    np.testing.assert_allclose(info["skill_loss"], -0.0625, rtol=1e-5)
    np.testing.assert_allclose(info["manager_loss"], -0.05, rtol=1e-5)
    np.testing.assert_allclose(info["value_loss"], 0.75, rtol=1e-6)
    np.testing.assert_allclose(loss, -0.0625 - 0.02 + 0.375, rtol=1e-5)
    assert float(info["n_decisions"]) == 2
    # |w − 1| > ε for both w = 2 and w = 0.7 (the min takes the unclipped 2.1 for the latter)
    np.testing.assert_allclose(info["manager_clip_fraction"], 1.0)

    # without the value loss; manager entries off the decision steps change nothing
    loss2, _ = hippo_loss(
        jnp.asarray(old_l + np.log(SKILL_RATIO)), old_l, SKILL_ADV,
        jnp.asarray(old_h + np.log([2.0, 0.01, 9.0, 0.7])), old_h,
        np.array([-1.0, -7.0, 7.0, 3.0]), DECISION, MEAN_PERIOD, EPS,
    )
    np.testing.assert_allclose(loss2, -0.0825, rtol=1e-5)

    # HierVPG on the same batch: −mean(wA) = −(1.5 + 0.5 − 2 + 0.55)/4 and −(−2 + 2.1)/2 / 2.5
    vpg, vinfo = hiervpg_loss(
        jnp.asarray(old_l + np.log(SKILL_RATIO)), old_l, SKILL_ADV,
        jnp.asarray(old_h + np.log(MAN_RATIO)), old_h, MAN_ADV, DECISION, MEAN_PERIOD,
    )
    np.testing.assert_allclose(vinfo["skill_loss"], -0.1375, rtol=1e-5)
    np.testing.assert_allclose(vpg, -0.1375 - 0.05 / 2.5, rtol=1e-5)


def test_hiervpg_gradient_equals_hippo_at_ratio_one():
    """With old log-probs = current ones (all ratios 1) the clipped and unclipped surrogates
    have the same gradient w.r.t. manager and skill parameters, ∇log π · A at both levels;
    after moving the parameters (ratios ≠ 1, some clipped) they differ."""
    n_skills, d_full, d_robot, act_dim, batch = 3, 4, 3, 2, 64
    keys = jax.random.split(jax.random.PRNGKey(1), 8)
    obs = jax.random.normal(keys[0], (batch, d_full))
    robot = obs[:, :d_robot]
    tr = jax.random.uniform(keys[1], (batch,))
    z_idx = jax.random.randint(keys[2], (batch,), 0, n_skills)
    z = jax.nn.one_hot(z_idx, n_skills)
    actions = jax.random.normal(keys[3], (batch, act_dim))
    adv_l = jax.random.normal(keys[4], (batch,))
    adv_h = jax.random.normal(keys[5], (batch,))
    decision = jnp.arange(batch) % 4 == 0
    manager, skill = Manager(n_skills), SkillPolicy(act_dim)
    params = (jit_init(manager.init)(keys[6], obs, tr), jit_init(skill.init)(keys[7], robot, tr, z))

    def log_probs(p):
        logp_h = categorical_log_prob(manager.apply(p[0], obs, tr), z_idx)
        mean, log_std = skill.apply(p[1], robot, tr, z)
        return logp_h, gaussian_log_prob(actions, mean, log_std)

    old_h, old_l = jax.jit(log_probs)(params)

    def clipped(p):
        lh, ll = log_probs(p)
        return hippo_loss(ll, old_l, adv_l, lh, old_h, adv_h, decision, 2.0, 0.1)[0]

    def vpg(p):
        lh, ll = log_probs(p)
        return hiervpg_loss(ll, old_l, adv_l, lh, old_h, adv_h, decision, 2.0)[0]

    def reinforce(p):  # ∇ of the explicit ĝ: mean_t ∇log π_l A + mean_dec ∇log π_h A / p̄
        lh, ll = log_probs(p)
        man = jnp.sum(jnp.where(decision, lh * adv_h, 0.0)) / jnp.sum(decision)
        return -(jnp.mean(ll * adv_l) + man / 2.0)

    @jax.jit
    def all_grads(p):
        return jax.grad(clipped)(p), jax.grad(vpg)(p), jax.grad(reinforce)(p)

    g_clip, g_vpg, g_ref = all_grads(params)
    leaves = jax.tree_util.tree_leaves
    assert sum(float(jnp.abs(x).sum()) for x in leaves(g_clip[0])) > 1e-3  # manager learns
    for a, b, c in zip(leaves(g_clip), leaves(g_vpg), leaves(g_ref), strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-4, atol=1e-6)
        np.testing.assert_allclose(a, c, rtol=1e-4, atol=1e-6)

    moved = jax.tree_util.tree_map(lambda x, g: x - 2.0 * g, params, g_clip)
    m_clip, m_vpg, _ = all_grads(moved)
    diffs = [float(jnp.max(jnp.abs(a - b)))
             for a, b in zip(leaves(m_clip), leaves(m_vpg), strict=True)]
    assert max(diffs) > 1e-4
