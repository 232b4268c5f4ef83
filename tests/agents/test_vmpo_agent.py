"""V-MPO agent: the bootstrap value of a truncated episode's last observation (plan interface 3)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from taskrl.agents.vmpo.agent import VMPOAgent
from taskrl.agents.vmpo.losses import VMPOHyperparams
from taskrl.agents.vmpo.networks import VMPONetwork
from taskrl.nets.popart import PopArtState, select_task, unnormalize

N, OBS, ACT, K = 3, 5, 2, 3
CORES = {
    "gru": (("d_model", 8),),
    "gtrxl": (("num_layers", 1), ("d_model", 8), ("num_heads", 2), ("memory_len", 4)),
    "mlp": (("d_model", 8), ("num_layers", 2)),
}


@pytest.fixture(scope="module", params=sorted(CORES))
def agent(request):
    net = VMPONetwork(ACT, request.param, CORES[request.param], head_hidden=16, num_tasks=K)
    ag = VMPOAgent(OBS, ACT, net, VMPOHyperparams(), seed=0)
    # Non-trivial per-task statistics, so that a missing de-normalisation would show.
    ag.state = ag.state._replace(popart=PopArtState(
        mu=jnp.array([1.0, -2.0, 5.0]), nu=jnp.array([5.0, 13.0, 34.0])))  # σ = 2, 3, 3
    return ag


def test_bootstrap_value_is_the_denormalised_value_after_the_cached_history(agent):
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(N, 4, OBS)).astype(np.float32)
    task_ids = np.array([0, 1, 2], np.int32)
    resets = np.zeros((N, 4), bool)
    resets[:, 0] = True
    # Act on the first three observations; the fourth is "final_obs" of the same episode.
    state = agent.initial_core_state(N)
    for t in range(3):
        _, state = agent.act(obs[:, t], state, resets[:, t], None, deterministic=True)
    before = [np.asarray(x).copy() for x in jax.tree_util.tree_leaves(state)]
    v = agent.bootstrap_value(obs[:, 3], state, task_ids)
    assert v.shape == (N,) and v.dtype == np.float32
    # The learner's segment pass over the four observations, value at the last one, σ n + μ.
    p = agent.state.params
    _, _, v_norm, _ = jax.jit(agent.net.apply)(p, jnp.asarray(obs), agent.initial_core_state(N),
                                               jnp.asarray(resets))
    tid = jnp.broadcast_to(jnp.asarray(task_ids)[:, None], (N, 4))
    expect = unnormalize(agent.state.popart, select_task(v_norm, tid), tid)[:, 3]
    np.testing.assert_allclose(v, expect, rtol=1e-4, atol=1e-4)
    # The core state is not advanced: asking again gives the same value, the state is intact.
    after = [np.asarray(x) for x in jax.tree_util.tree_leaves(state)]
    for a, b in zip(before, after, strict=True):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(agent.bootstrap_value(obs[:, 3], state, task_ids), v)
    # The task id selects the head and its statistics.
    v_other = agent.bootstrap_value(obs[:, 3], state, np.array([2, 0, 1], np.int32))
    assert not np.allclose(v_other, v)


def test_bootstrap_value_params_override(agent):
    rng = np.random.default_rng(1)
    obs = rng.normal(size=(N, OBS)).astype(np.float32)
    state = agent.initial_core_state(N)
    ids = np.zeros(N, np.int32)
    other = jax.tree_util.tree_map(lambda x: x * 1.5, agent.state.params)
    v_online = agent.bootstrap_value(obs, state, ids)
    np.testing.assert_array_equal(agent.bootstrap_value(obs, state, ids, agent.state.params),
                                  v_online)
    assert not np.allclose(agent.bootstrap_value(obs, state, ids, other), v_online)


def test_bootstrap_value_single_head_ignores_task_ids():
    net = VMPONetwork(ACT, "mlp", CORES["mlp"], head_hidden=16, num_tasks=1)
    ag = VMPOAgent(OBS, ACT, net, VMPOHyperparams(), seed=0)
    obs = np.ones((N, OBS), np.float32)
    v = ag.bootstrap_value(obs, (), np.array([0, 4, 9], np.int32))
    np.testing.assert_allclose(v, v[0])


# ---- learner_microbatches: the same update computed in chunks of the batch ------------------
def _learner_batch(rng: np.random.Generator, b: int, n: int) -> dict[str, np.ndarray]:
    return {
        "obs": rng.normal(size=(b, n + 1, OBS)).astype(np.float32),
        "actions": rng.normal(size=(b, n + 1, ACT)).astype(np.float32),
        "rewards": rng.normal(size=(b, n + 1)).astype(np.float32),
        "dones": rng.random((b, n + 1)) < 0.1,
        "resets": rng.random((b, n + 1)) < 0.1,
        "task_ids": rng.integers(0, K, (b, n + 1)),
    }


def _gradient_at_float_noise(agent: VMPOAgent) -> list[np.ndarray]:
    """Per leaf of ``(params, multipliers, popart)``: True where the network parameter's RMS
    gradient over the steps taken (Adam's second moment, bias-corrected) is below 1e-6, i.e.
    at float32 summation noise, where Adam's ``m / (√v + ε)`` amplifies a different summation
    order into a step of either sign; the multipliers and PopArt are all False."""
    import optax

    params = agent.state.params
    adam = next(s for s in jax.tree_util.tree_leaves(
        agent.state.opt_state, is_leaf=lambda s: isinstance(s, optax.ScaleByAdamState))
        if isinstance(s, optax.ScaleByAdamState)
        and jax.tree_util.tree_structure(s.nu[0]) == jax.tree_util.tree_structure(params))
    steps = int(adam.count)
    floor = [np.sqrt(np.asarray(nu) / (1 - 0.999**steps)) < 1e-6
             for nu in jax.tree_util.tree_leaves(adam.nu[0])]
    rest = jax.tree_util.tree_leaves((agent.state.multipliers, agent.state.popart))
    return floor + [np.zeros(np.shape(x), bool) for x in rest]


@pytest.mark.parametrize("core", sorted(CORES))
def test_microbatched_learner_step_equals_the_full_batch_step(core):
    """Two learner steps with ``learner_microbatches`` 2 and 4 give the parameters, the
    multipliers, the PopArt statistics and the losses of the full-batch step (float32 summation
    order aside), from a core state with history in it (GTrXL memory is batch axis 1).
    Adam turns float noise in a near-zero gradient entry into up to a few % of a step
    (lr 1e-4), so parameters are compared to 2e-5; a wrong gradient moves entries by ≈ lr
    per step. Entries whose gradient is at float noise itself (RMS < 1e-6; the GTrXL under
    nn.scan has one in layer 0's W_R, ≈ 4e-9, that Adam turns into 0.4 of a step) are only
    held to Adam's largest step. tests/nets/test_microbatch.py compares the gradients themselves."""
    net = VMPONetwork(ACT, core, CORES[core], head_hidden=16, num_tasks=K)
    rng = np.random.default_rng(0)
    b, n = 8, 5
    batches = [_learner_batch(rng, b, n) for _ in range(2)]
    warm = VMPOAgent(OBS, ACT, net, VMPOHyperparams(), seed=1)
    core_state = warm.initial_core_state(b)
    _, core_state = warm.act(rng.normal(size=(b, OBS)).astype(np.float32), core_state,
                             np.zeros(b, bool), rng)
    results, agents = {}, {}
    for k in (1, 2, 4):
        ag = VMPOAgent(OBS, ACT, net, VMPOHyperparams(learner_microbatches=k,
                                                     multiplier_lr=1e-2), seed=0)
        infos = [ag.learn(batch, core_state) for batch in batches]
        results[k] = (jax.tree_util.tree_leaves((ag.state.params, ag.state.multipliers,
                                                 ag.state.popart)), infos)
        agents[k] = ag
    leaves1, infos1 = results[1]
    noise = _gradient_at_float_noise(agents[1])
    moved = max(float(np.max(np.abs(np.asarray(a) - np.asarray(c)))) for a, c in zip(
        leaves1, jax.tree_util.tree_leaves(VMPOAgent(OBS, ACT, net, VMPOHyperparams(), 0)
                                           .state.params), strict=False))
    assert moved > 1e-5  # the steps changed the parameters
    for k in (2, 4):
        leaves, infos = results[k]
        for a, c, floor in zip(leaves1, leaves, noise, strict=True):
            a, c = np.asarray(a), np.asarray(c)
            np.testing.assert_allclose(c[~floor], a[~floor], rtol=1e-4, atol=2e-5)
            # gradient ≈ 0: Adam may turn its float noise into any step up to ≈ lr
            assert np.all(np.abs(c[floor] - a[floor]) <= 2 * 2 * 1e-4)
        for i1, ik in zip(infos1, infos, strict=True):
            assert ik["loss"] == pytest.approx(i1["loss"], rel=1e-4, abs=1e-6)
            assert ik["top_count"] == i1["top_count"]


def test_microbatches_must_divide_the_batch():
    from taskrl.config import VMPOConfig
    from taskrl.errors import TaskRLError

    with pytest.raises(TaskRLError, match="learner_microbatches=3 must divide batch_size=64"):
        VMPOConfig(batch_size=64, learner_microbatches=3).validate()
