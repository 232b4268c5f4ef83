"""Micro-batched forward passes and vector-Jacobian products equal the full-batch ones."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from taskrl.nets.cores import GTrXLState, make_core
from taskrl.nets.microbatch import chunked_apply, chunked_vjp, merge_batch, split_batch


def test_split_and_merge_batch_on_a_non_leading_batch_axis():
    x = jnp.arange(2 * 6 * 3).reshape(2, 6, 3)  # batch axis 1, like the GTrXL memory
    chunks = split_batch(x, 1, 3)
    assert chunks.shape == (3, 2, 2, 3)
    np.testing.assert_array_equal(chunks[1], x[:, 2:4])
    y = jnp.arange(12).reshape(6, 2)
    np.testing.assert_array_equal(merge_batch(split_batch(y, 0, 2)), y)
    with pytest.raises(ValueError, match="does not split into 4 micro-batches"):
        split_batch(y, 0, 4)


@pytest.mark.parametrize("k", [2, 4])
def test_gtrxl_features_and_gradients_in_micro_batches(k):
    """A 2-layer GTrXL over 8 segments with memory: the chunked features equal the full pass,
    and the chunked vjp of a random cotangent equals the full-batch vjp, tensor by tensor."""
    core = make_core("gtrxl", num_layers=2, d_model=8, num_heads=2, memory_len=4)
    rng = np.random.default_rng(0)
    b, t = 8, 5
    obs = jnp.asarray(rng.normal(size=(b, t, 3)), jnp.float32)
    resets = jnp.asarray(rng.random((b, t)) < 0.2)
    state0 = core.initial_state(b)
    params = core.init(jax.random.key(0), obs, state0, resets)
    _, state = core.apply(params, obs, state0, resets)  # memory with history in it
    assert isinstance(state, GTrXLState)

    def features(p, o, s, r):
        return core.apply(p, o, s, r)[0]

    axes = (0, GTrXLState(1, 0), 0)
    full, pull = jax.vjp(lambda p: features(p, obs, state, resets), params)
    chunked = chunked_apply(features, params, (obs, state, resets), axes, k)
    np.testing.assert_allclose(chunked, full, rtol=1e-5, atol=1e-6)
    cot = jnp.asarray(rng.normal(size=full.shape), jnp.float32)
    want = pull(cot)[0]
    got = chunked_vjp(features, params, (obs, state, resets), axes, cot, k)
    for (path, w), g in zip(jax.tree_util.tree_leaves_with_path(want),
                            jax.tree_util.tree_leaves(got), strict=True):
        scale = float(jnp.max(jnp.abs(w)))
        assert scale > 0, path
        np.testing.assert_allclose(g, w, rtol=1e-4, atol=1e-5 * scale,
                                   err_msg=jax.tree_util.keystr(path))
