"""Memory cores behind one interface (taskrl.nets.cores): shapes, step == segment, resets.

Small sizes; each core's jitted segment and step functions are built once per module.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from taskrl.agents.state import jit_init
from taskrl.nets.cores import GTrXLState, make_core

B, T, D_IN, D = 3, 6, 4, 8
ATOL = 2e-5
KINDS = {
    "gtrxl": {"num_layers": 1, "d_model": D, "num_heads": 2, "memory_len": 4},
    "gru": {"d_model": D},
    "mlp": {"d_model": D, "num_layers": 2},
}


def _inputs():
    rng = np.random.default_rng(0)
    x = jnp.asarray(rng.normal(size=(B, 2 * T, D_IN)), jnp.float32)
    resets = np.zeros((B, 2 * T), bool)
    resets[0, 3] = resets[1, T + 2] = True
    return x, jnp.asarray(resets)


@pytest.fixture(scope="module", params=sorted(KINDS))
def core(request):
    kind = request.param
    model = make_core(kind, **KINDS[kind])
    x, resets = _inputs()
    state0 = model.initial_state(B)
    params = jit_init(model.init)(jax.random.key(0), x[:, :T], state0, resets[:, :T])
    seg = jax.jit(model.apply)
    step = jax.jit(lambda p, *a: model.apply(p, *a, method="step"))
    return {
        "kind": kind, "model": model, "params": params, "x": x, "resets": resets,
        "state0": state0, "seg": seg, "step": step,
    }


def run_segments(core, x, resets, state=None):
    state = core["state0"] if state is None else state
    outs = []
    for s in range(0, x.shape[1], T):
        out, state = core["seg"](core["params"], x[:, s : s + T], state, resets[:, s : s + T])
        outs.append(out)
    return jnp.concatenate(outs, axis=1), state


def run_steps(core, x, resets, state=None):
    state = core["state0"] if state is None else state
    outs = []
    for t in range(x.shape[1]):
        out, state = core["step"](core["params"], x[:, t], state, resets[:, t])
        outs.append(out)
    return jnp.stack(outs, axis=1), state


def test_shapes_and_state(core):
    out, state = core["seg"](core["params"], core["x"][:, :T], core["state0"],
                             core["resets"][:, :T])
    assert out.shape == (B, T, D)
    assert core["model"].d_model == D
    shapes = jax.tree_util.tree_map(jnp.shape, state)
    assert shapes == jax.tree_util.tree_map(jnp.shape, core["state0"])
    if core["kind"] == "gtrxl":
        assert isinstance(state, GTrXLState)
        assert state.memory.shape == (1, B, 4, D) and state.valid.shape == (B, 4)
    elif core["kind"] == "gru":
        assert state.shape == (B, D)
    else:
        assert state == ()


def test_step_equals_segments(core):
    seg_out, seg_state = run_segments(core, core["x"], core["resets"])
    step_out, step_state = run_steps(core, core["x"], core["resets"])
    np.testing.assert_allclose(step_out, seg_out, atol=ATOL)
    for a, b in zip(jax.tree_util.tree_leaves(step_state), jax.tree_util.tree_leaves(seg_state),
                    strict=True):
        np.testing.assert_allclose(a, b, atol=ATOL)


def test_reset_equals_fresh_start(core):
    """After a reset, a core behaves as if started afresh at that step (row 1: step T + 2)."""
    x, resets = core["x"], core["resets"]
    out, _ = run_segments(core, x, resets)
    s = T + 2
    n = 2 * T - s
    tail = jnp.concatenate([x[:, s:], jnp.zeros((B, T - n, D_IN))], axis=1)  # one segment
    fresh, _ = run_segments(core, tail, jnp.zeros((B, T), bool).at[:, 0].set(True))
    np.testing.assert_allclose(out[1, s:], fresh[1, :n], atol=ATOL)


def test_history_matters_unless_memoryless(core):
    x, resets = core["x"], jnp.zeros((B, 2 * T), bool)
    x2 = x.at[:, :T].add(jax.random.normal(jax.random.key(1), (B, T, D_IN)))
    a, _ = run_segments(core, x, resets)
    b, _ = run_segments(core, x2, resets)
    diff = float(jnp.abs(a[:, T:] - b[:, T:]).max())
    if core["kind"] == "mlp":
        assert diff == 0.0
    else:
        assert diff > 1e-3


def test_mlp_core_is_per_step():
    model = make_core("mlp", d_model=D, num_layers=1, input_layer_norm=False)
    x, resets = _inputs()
    params = model.init(jax.random.key(0), x, (), resets)
    out, state = model.apply(params, x, (), resets)
    perm = np.random.default_rng(1).permutation(2 * T)
    out_p, _ = model.apply(params, x[:, perm], (), resets)
    assert out.shape == (B, 2 * T, D) and state == ()
    np.testing.assert_allclose(out_p, out[:, perm], atol=1e-6)


def test_gru_hidden_state_is_zeroed_at_reset():
    """At a reset the GRU's output equals that of a zero state, whatever came before."""
    model = make_core("gru", d_model=D)
    x, _ = _inputs()
    resets = jnp.ones((B, 1), bool)
    params = model.init(jax.random.key(0), x[:, :1], model.initial_state(B), resets)
    junk = jax.random.normal(jax.random.key(2), (B, D))
    a, _ = model.apply(params, x[:, :1], junk, resets)
    b, _ = model.apply(params, x[:, :1], model.initial_state(B), resets)
    np.testing.assert_allclose(a, b, atol=1e-6)
    c, _ = model.apply(params, x[:, :1], junk, jnp.zeros((B, 1), bool))
    assert float(jnp.abs(a - c).max()) > 1e-3


def test_make_core_rejects_unknown():
    with pytest.raises(ValueError, match="unknown core kind"):
        make_core("lstm")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="memory_len"):
        make_core("gru", d_model=8, memory_len=4)
