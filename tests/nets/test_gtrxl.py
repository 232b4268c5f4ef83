"""Gated Transformer-XL (thesis 003, Eq. 2.18-2.20): gates at init, memory, episode masks,
step-by-step acting, stop-gradient, relative-position formulations.

Compiling costs seconds on 2 CPU cores, so one small model (2 layers, d_model 16, 2 heads,
memory 8, segments of 8) and its jitted functions are shared by the whole module.
"""

from __future__ import annotations

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from taskrl.agents.state import jit_init
from taskrl.nets.gtrxl import (
    GRUGate,
    GTrXL,
    _skew,
    attention_mask,
    has_scanned_layers,
    stack_layer_params,
    unstack_layer_params,
)

B, T, M, D_IN = 3, 8, 8, 5
CFG = {
    "num_layers": 2, "d_model": 16, "num_heads": 2, "mlp_ratio": 4, "memory_len": M,
    "gate_bias": 2.0,
}
ATOL = 2e-5  # same maths, different shapes / summation order


@pytest.fixture(scope="module")
def net():
    model = GTrXL(**CFG)
    rng = np.random.default_rng(0)
    x = jnp.asarray(rng.normal(size=(B, 2 * T, D_IN)), jnp.float32)
    resets = np.zeros((B, 2 * T), bool)
    resets[0, 5] = resets[1, 11] = resets[2, 0] = resets[2, 9] = True
    mem0, valid0 = model.initial_memory(B)
    params = jit_init(model.init)(jax.random.key(0), x[:, :T], mem0, valid0,
                                  jnp.asarray(resets[:, :T]))
    apply = jax.jit(model.apply)
    step = jax.jit(lambda p, *a: model.apply(p, *a, method=GTrXL.step))
    return {
        "model": model, "params": params, "x": x, "resets": jnp.asarray(resets), "mem0": mem0,
        "valid0": valid0, "apply": apply, "step": step,
    }


def two_segments(net, x, resets, mem=None, valid=None):
    mem = net["mem0"] if mem is None else mem
    valid = net["valid0"] if valid is None else valid
    o1, mem1, v1 = net["apply"](net["params"], x[:, :T], mem, valid, resets[:, :T])
    o2, mem2, v2 = net["apply"](net["params"], x[:, T:], mem1, v1, resets[:, T:])
    return jnp.concatenate([o1, o2], axis=1), mem2, v2


def changed(a, b):
    """Smallest over steps of the largest feature change: > 0 iff every step changed."""
    return jnp.abs(a - b).max(axis=-1).min()


def test_shapes(net):
    out, mem, valid = net["apply"](
        net["params"], net["x"][:, :T], net["mem0"], net["valid0"], net["resets"][:, :T]
    )
    assert out.shape == (B, T, CFG["d_model"])
    assert mem.shape == (CFG["num_layers"], B, M, CFG["d_model"])
    assert valid.shape == (B, M) and valid.dtype == jnp.bool_
    assert net["mem0"].shape == mem.shape and not net["valid0"].any()
    o1, m1, v1 = net["step"](
        net["params"], net["x"][:, 0], net["mem0"], net["valid0"], net["resets"][:, 0]
    )
    assert o1.shape == (B, CFG["d_model"]) and m1.shape == mem.shape and v1.shape == (B, M)


def test_skew_matches_definition():
    """``_skew`` puts the score of distance ``M + t − k`` at key ``k`` (window ``t..M+t``)."""
    t, m = 5, 4
    rel = np.random.default_rng(1).normal(size=(2, t, m + 1)).astype(np.float32)
    out = np.asarray(_skew(jnp.asarray(rel), m))
    assert out.shape == (2, t, m + t)
    for i in range(t):
        for k in range(m + t):
            dist = m + i - k
            want = rel[:, i, m - dist] if 0 <= dist <= m else 0.0
            np.testing.assert_array_equal(out[:, i, k], want)


def test_attention_mask_matches_definition():
    rng = np.random.default_rng(2)
    t, m = 6, 4
    valid = rng.random((3, m)) < 0.7
    resets = rng.random((3, t)) < 0.3
    mask, new_valid = map(np.asarray, attention_mask(jnp.asarray(valid), jnp.asarray(resets), m))
    for b in range(3):
        for i in range(t):
            start = max([m + s for s in range(i + 1) if resets[b, s]], default=0)
            for k in range(m + t):
                ok = (i <= k <= m + i) and k >= start and (k >= m or valid[b, k])
                assert mask[b, i, k] == ok
        start = max([m + s for s in range(t) if resets[b, s]], default=0)
        keep = [(k >= m or valid[b, k]) and k >= start for k in range(m + t)][t:]
        np.testing.assert_array_equal(new_valid[b], keep)


def test_gate_starts_near_identity():
    """Eq. 2.19: ``g(x, y) − x = z ⊙ (ĥ − x)`` with ``z = σ(W_z y + U_z x − b_g)``.

    For small inputs the pre-activation is ``−b_g``, so ``z = σ(−2) ≈ 0.119`` exactly in the
    limit. For unit-scale inputs the lecun-normal ``W_z y + U_z x`` has variance ≈ 2, which
    spreads ``z`` around ``σ(−2)`` (mean ≈ 0.18), and ``|ĥ − x| ≈ |x|``: so one gate moves the
    residual stream by roughly 20 % (bound used: 35 %), against ≈ 50 % with ``b_g = 0``.
    """
    gate = GRUGate(gate_bias=2.0)
    rng = np.random.default_rng(3)
    x = jnp.asarray(rng.normal(size=(512, 16)), jnp.float32)
    y = jnp.asarray(rng.normal(size=(512, 16)), jnp.float32)
    params = gate.init(jax.random.key(1), x, y)
    small, inter = gate.apply(params, 1e-4 * x, 1e-4 * y, mutable=["intermediates"])
    z_small = inter["intermediates"]["z"][0]
    np.testing.assert_allclose(z_small, jax.nn.sigmoid(-2.0), atol=1e-3)
    # g − x = z (ĥ − x) with ĥ ≈ W_g y + U_g (r x) linear in the inputs: ≈ σ(−2)·|ĥ − x|.
    assert float(jnp.linalg.norm(small - 1e-4 * x) / jnp.linalg.norm(1e-4 * x)) < 0.3
    g, inter = gate.apply(params, x, y, mutable=["intermediates"])
    z = inter["intermediates"]["z"][0]
    assert 0.12 < float(z.mean()) < 0.25
    assert float(jnp.linalg.norm(g - x) / jnp.linalg.norm(x)) < 0.35
    _, inter0 = gate.apply(zero_gate_bias(params), x, y, mutable=["intermediates"])
    assert 0.4 < float(inter0["intermediates"]["z"][0].mean()) < 0.6


def zero_gate_bias(params):
    """The same weights with every gate bias ``b_g`` set to 0."""
    return jax.tree_util.tree_map_with_path(
        lambda path, leaf: jnp.zeros_like(leaf) if "b_g" in jax.tree_util.keystr(path) else leaf,
        params,
    )


def _embedding(params, x):
    p = params["params"]
    return nn.Dense(CFG["d_model"]).apply(
        {"params": p["embed"]}, nn.LayerNorm().apply({"params": p["ln_in"]}, x)
    )


def test_network_starts_near_input_projection(net):
    """With ``b_g = 2`` the 4 gates of 2 layers leave the output close to the input projection
    ``E⁰`` (relative error ≈ 0.5 measured: about 20 % per gate, see the gate test; bound 0.7,
    cosine ≥ 0.8); with ``b_g = 0`` the output is nearly unrelated to ``E⁰``."""
    x, resets = net["x"][:, :T], net["resets"][:, :T]
    e0 = _embedding(net["params"], x)
    out, _, _ = net["apply"](net["params"], x, net["mem0"], net["valid0"], resets)
    rel = float(jnp.linalg.norm(out - e0) / jnp.linalg.norm(e0))
    cos = float(jnp.sum(out * e0) / (jnp.linalg.norm(out) * jnp.linalg.norm(e0)))
    assert rel < 0.7 and cos > 0.8, (rel, cos)
    out0, _, _ = net["apply"](
        zero_gate_bias(net["params"]), x, net["mem0"], net["valid0"], resets
    )
    rel0 = float(jnp.linalg.norm(out0 - e0) / jnp.linalg.norm(e0))
    assert rel0 > 0.85 and rel0 > rel + 0.25, (rel, rel0)


def test_segments_with_memory_equal_one_long_segment(net):
    """Two segments of T with memory (M ≥ T) == one segment of 2T: same second half."""
    out, mem2, valid2 = two_segments(net, net["x"], net["resets"])
    long_out, long_mem, long_valid = net["apply"](  # the same model on one segment of 2T
        net["params"], net["x"], net["mem0"], net["valid0"], net["resets"]
    )
    np.testing.assert_allclose(out[:, T:], long_out[:, T:], atol=ATOL)
    np.testing.assert_allclose(out[:, :T], long_out[:, :T], atol=ATOL)
    np.testing.assert_allclose(mem2, long_mem, atol=ATOL)
    np.testing.assert_array_equal(valid2, long_valid)


def test_step_by_step_equals_segments(net):
    seg_out, seg_mem, seg_valid = two_segments(net, net["x"], net["resets"])
    mem, valid, outs = net["mem0"], net["valid0"], []
    for t in range(2 * T):
        o, mem, valid = net["step"](net["params"], net["x"][:, t], mem, valid, net["resets"][:, t])
        outs.append(o)
    np.testing.assert_allclose(jnp.stack(outs, axis=1), seg_out, atol=ATOL)
    np.testing.assert_allclose(mem, seg_mem, atol=ATOL)
    np.testing.assert_array_equal(valid, seg_valid)


def test_reset_within_segment_hides_the_past(net):
    """Batch row 0 resets at step 5: its steps ≥ 5 ignore everything before."""
    x, resets = net["x"][:, :T], net["resets"][:, :T]
    x2 = x.at[0, :5].add(jax.random.normal(jax.random.key(11), (5, D_IN)))  # not a shift:
    # the input LayerNorm would remove that
    a, _, _ = net["apply"](net["params"], x, net["mem0"], net["valid0"], resets)
    b, _, _ = net["apply"](net["params"], x2, net["mem0"], net["valid0"], resets)
    np.testing.assert_allclose(a[0, 5:], b[0, 5:], atol=ATOL)
    assert float(changed(a[0, :5], b[0, :5])) > 1e-3
    np.testing.assert_array_equal(a[1:], b[1:])


def test_reset_hides_the_memory(net):
    """A reset in the second segment hides the first segment (memory) from steps after it,
    and the memory handed on holds only the new episode."""
    x, resets = net["x"], net["resets"]  # row 1 resets at 11 = T + 3, row 2 at T + 1
    x2 = x.at[:, :T].add(jax.random.normal(jax.random.key(12), (B, T, D_IN)))
    a, mem_a, valid_a = two_segments(net, x, resets)
    b, mem_b, _ = two_segments(net, x2, resets)
    np.testing.assert_allclose(a[1, T + 3 :], b[1, T + 3 :], atol=ATOL)
    np.testing.assert_allclose(a[2, T + 1 :], b[2, T + 1 :], atol=ATOL)
    assert float(changed(a[1, T : T + 3], b[1, T : T + 3])) > 1e-3  # before the reset
    assert float(changed(a[0, T:], b[0, T:])) > 1e-3  # no reset: the memory is used
    np.testing.assert_allclose(mem_a[:, 1:], mem_b[:, 1:], atol=ATOL)
    np.testing.assert_array_equal(valid_a[1], np.arange(M) >= M - (T - 3))


def test_reset_at_segment_start_equals_fresh_memory(net):
    """Garbage memory marked valid is ignored when the segment starts a new episode."""
    x = net["x"][:, :T]
    resets = jnp.zeros((B, T), bool).at[:, 0].set(True)
    junk = jax.random.normal(jax.random.key(5), net["mem0"].shape)
    a, mem_a, valid_a = net["apply"](net["params"], x, junk, jnp.ones((B, M), bool), resets)
    b, mem_b, valid_b = net["apply"](net["params"], x, net["mem0"], net["valid0"], resets)
    np.testing.assert_allclose(a, b, atol=ATOL)
    np.testing.assert_allclose(mem_a, mem_b, atol=ATOL)
    np.testing.assert_array_equal(valid_a, valid_b)


def test_memory_is_used_without_resets(net):
    x, no_resets = net["x"][:, :T], jnp.zeros((B, T), bool)
    junk = jax.random.normal(jax.random.key(6), net["mem0"].shape)
    valid = jnp.ones((B, M), bool)
    a, _, _ = net["apply"](net["params"], x, junk, valid, no_resets)
    other = jax.random.normal(jax.random.key(10), junk.shape)
    b, _, _ = net["apply"](net["params"], x, other, valid, no_resets)
    assert float(jnp.abs(a - b).max()) > 1e-2


def test_output_sees_exactly_context_length_steps_back(net):
    """An input at step 0 reaches the outputs up to step L·M and none after (no resets)."""
    horizon = net["model"].context_length
    assert horizon == CFG["num_layers"] * M
    n = horizon + 4
    x = jnp.asarray(np.random.default_rng(3).normal(size=(B, n, D_IN)), jnp.float32)
    x2 = x.at[:, 0].add(jax.random.normal(jax.random.key(13), (B, D_IN)))
    no_resets = jnp.zeros((B,), bool)

    def outputs(inputs):
        mem, valid, outs = net["mem0"], net["valid0"], []
        for t in range(n):
            o, mem, valid = net["step"](net["params"], inputs[:, t], mem, valid, no_resets)
            outs.append(o)
        return jnp.stack(outs, axis=1)

    a, b = outputs(x), outputs(x2)
    assert float(changed(a[:, : horizon + 1], b[:, : horizon + 1])) > 1e-6
    np.testing.assert_array_equal(a[:, horizon + 1 :], b[:, horizon + 1 :])


def test_gradients_reach_params_but_not_memory(net):
    model, params = net["model"], net["params"]
    x, resets = net["x"][:, :T], net["resets"][:, :T]
    mem = jax.random.normal(jax.random.key(7), net["mem0"].shape)
    valid = jnp.ones((B, M), bool)

    def loss(p, m):
        out, new_mem, _ = model.apply(p, x, m, valid, resets)
        return jnp.mean(out**2) + jnp.mean(new_mem**2)

    def mem_only(p):
        return jnp.sum(model.apply(p, x, mem, valid, resets)[1])

    g_params, g_mem = jax.jit(jax.grad(loss, argnums=(0, 1)))(params, mem)
    for path, leaf in jax.tree_util.tree_leaves_with_path(g_params):
        assert bool(jnp.all(jnp.isfinite(leaf))), path
        assert float(jnp.linalg.norm(leaf)) > 0.0, jax.tree_util.keystr(path)
    np.testing.assert_array_equal(g_mem, 0.0)
    g_new = jax.jit(jax.grad(mem_only))(params)
    assert all(float(jnp.abs(g).max()) == 0.0 for g in jax.tree_util.tree_leaves(g_new))


def test_table_formulation_equals_shift(net):
    table = GTrXL(**CFG, rel_pos="table")
    x, resets = net["x"][:, :T], net["resets"][:, :T]
    junk = jax.random.normal(jax.random.key(8), net["mem0"].shape)
    valid = jnp.asarray(np.random.default_rng(4).random((B, M)) < 0.6)
    a = net["apply"](net["params"], x, junk, valid, resets)
    b = jax.jit(table.apply)(net["params"], x, junk, valid, resets)
    for u, w in zip(a, b, strict=True):
        np.testing.assert_allclose(u, w, atol=ATOL)


def test_relative_positions_matter(net):
    """Permuting the memory changes the output (positions are encoded)."""
    x, no_resets = net["x"][:, :T], jnp.zeros((B, T), bool)
    junk = jax.random.normal(jax.random.key(9), net["mem0"].shape)
    valid = jnp.ones((B, M), bool)
    a, _, _ = net["apply"](net["params"], x, junk, valid, no_resets)
    b, _, _ = net["apply"](net["params"], x, junk[:, :, ::-1], valid, no_resets)
    assert float(jnp.abs(a - b).max()) > 1e-3


def test_bad_head_count():
    model = GTrXL(**{**CFG, "num_heads": 3})
    mem, valid = model.initial_memory(1)
    with pytest.raises(ValueError, match="divisible"):
        model.init(jax.random.key(0), jnp.zeros((1, 2, D_IN)), mem, valid, jnp.zeros((1, 2), bool))


def test_scanned_layers_equal_the_loop_in_outputs_and_gradients(net):
    """``scan_layers=True`` (one layer body under ``nn.scan``) and the default Python loop of
    ``layer_0`` ... compute the same function: the loop's params stacked by
    :func:`stack_layer_params` give the scanned model the loop's outputs, next memory and
    gradients (the gradients stacked the same way), over two segments with resets."""
    scan = GTrXL(**CFG, scan_layers=True)
    x, resets = net["x"][:, :T], net["resets"][:, :T]
    p_loop = net["params"]
    assert {"layer_0", "layer_1"} <= set(p_loop["params"]) and "layers" not in p_loop["params"]
    p_scan = stack_layer_params(p_loop, CFG["num_layers"])
    own = scan.init(jax.random.key(5), x, net["mem0"], net["valid0"], resets)
    assert jax.tree.structure(p_scan) == jax.tree.structure(own)
    assert has_scanned_layers(p_scan) and not has_scanned_layers(p_loop)
    apply_scan = jax.jit(scan.apply)
    mem, valid = net["mem0"], net["valid0"]
    mem_s, valid_s = mem, valid
    for seg in range(2):
        xs, rs = net["x"][:, seg * T:(seg + 1) * T], net["resets"][:, seg * T:(seg + 1) * T]
        out, mem, valid = net["apply"](p_loop, xs, mem, valid, rs)
        out_s, mem_s, valid_s = apply_scan(p_scan, xs, mem_s, valid_s, rs)
        np.testing.assert_allclose(out_s, out, atol=ATOL)
        np.testing.assert_allclose(mem_s, mem, atol=ATOL)
        np.testing.assert_array_equal(valid_s, valid)

    def loss(model):
        return lambda p: jnp.mean(model.apply(p, x, net["mem0"], net["valid0"], resets)[0] ** 2)

    g_loop = jax.jit(jax.grad(loss(net["model"])))(p_loop)  # jitted: one compile each, not
    g_scan = jax.jit(jax.grad(loss(scan)))(p_scan)  # hundreds of op-by-op dispatches
    for a, b in zip(jax.tree.leaves(stack_layer_params(g_loop, CFG["num_layers"])),
                    jax.tree.leaves(g_scan), strict=True):
        np.testing.assert_allclose(b, a, atol=ATOL)
    assert float(jnp.abs(g_scan["params"]["layers"]["mha"]["W_Q"][1]).max()) > 0  # layer 2 too


def test_stacking_layer_params_round_trips_through_optimiser_states(net):
    """``unstack_layer_params`` inverts ``stack_layer_params`` anywhere a GTrXL's params sit:
    nested in a bigger dict and inside optax's NamedTuple states (Adam's moments)."""
    import optax

    tree = {"core": {"net": net["params"]["params"]}, "head": {"w": jnp.ones(3)}}
    opt = optax.adam(1e-3).init(tree)
    scanned = stack_layer_params((tree, opt), CFG["num_layers"])
    assert set(scanned[0]["core"]["net"]) == {"embed", "ln_in", "layers"}
    assert set(scanned[1][0].mu["core"]["net"]) == {"embed", "ln_in", "layers"}
    back = unstack_layer_params(scanned, CFG["num_layers"])
    assert jax.tree.structure(back) == jax.tree.structure((tree, opt))
    for a, b in zip(jax.tree.leaves(back), jax.tree.leaves((tree, opt)), strict=True):
        np.testing.assert_array_equal(a, b)
