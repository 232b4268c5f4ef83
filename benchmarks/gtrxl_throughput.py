"""GTrXL throughput on CPU: learner updates and acting latency (thesis 003 model, App. C).

Shape: 6 layers, d_model 64, 4 heads, feed-forward 4 × 64, memory 64, segments of 64,
learner batch 128, inputs of width 64 (``taskrl.nets.gtrxl.GTrXL`` defaults).

1. **Learner**: jitted ``value_and_grad`` of ``mean(out²)`` + an optax Adam step (params and
   optimiser state donated), after a warm-up call that pays the compile. Reports seconds per
   update (median), samples/s (``B · T`` / s) and process CPU-seconds per update. Each variant
   runs in its own worker process (PyTorch's threads in the same process as XLA slow XLA down),
   all compiled first and then timed round-robin, one update each per round, so they share the
   background load and paired ratios are per round: ``shift`` (default, skewed relative
   scores), ``shift, oneDNN`` (``XLA_FLAGS=--xla_cpu_use_onednn=true``), ``table``
   (relative-embedding table), ``shift`` under ``jax.default_matmul_precision("float32")``,
   ``shift, 4 micro-batches`` (the V-MPO learner with ``learner_microbatches=4``, as the
   thesis-size presets train: the figure ``learner_seconds_per_update``), and, with PyTorch
   importable, the same architecture in PyTorch eager (2 threads). Goal (issue 9):
   ``learner_seconds_per_update`` ≤ ``torch_eager_seconds_per_update``.
2. **XLA flags**: the learner is rerun in subprocesses under other ``XLA_FLAGS`` and on one
   core (``sched_setaffinity``), fewer repeats.
3. **Acting**: 16 parallel envs, three segments of 64 steps. ``cached``: ``GTrXL.step`` on the
   cached per-layer memory (one query per layer). ``recompute``: the original code's way, the
   whole current segment is run through the network at every step with the memory held fixed
   over the segment, and the output at the current step taken. Host → device → host included
   (numpy observations in, numpy features out), as an actor would. The two give the same
   features (checked).

The machine may be shared with other CPU-heavy jobs: the load average is recorded at each
stage, and ratios from the same loop are the numbers to trust.

Usage::

    python benchmarks/gtrxl_throughput.py            # full (about 4 minutes on 2 cores)
    python benchmarks/gtrxl_throughput.py --quick    # smoke run
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import os
import platform
import statistics
import subprocess
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")  # torch on a shared machine, see sac_throughput

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from _results import RESULTS_DIR, write_results

L, D, H, MLP_RATIO, M, T, B, D_IN = 6, 64, 4, 4, 64, 64, 128, 64
N_ENVS = 16
FLAG_VARIANTS = {
    "xla_cpu_multi_thread_eigen=false": {"XLA_FLAGS": "--xla_cpu_multi_thread_eigen=false"},
    "ynn_fusion_type=dot (no YNN eltwise/reduce fusions)": {
        "XLA_FLAGS": "--xla_cpu_experimental_ynn_fusion_type=dot"
    },
    "one core (sched_setaffinity {0})": {"GTRXL_BENCH_ONE_CORE": "1"},
}

EXPLORATION = """\
## Formulations tried while writing `taskrl/nets/gtrxl.py` (separate runs, not this one)

Same shape, fwd + bwd (`value_and_grad`, no optimiser) of a pure-JAX copy of the layer, one
process per variant, 5 repeats; load average 1-7 during these runs, so differences under
about 10 % are noise. CPU-s is process CPU time (both threads), the steadier number here.

| variant | wall s | CPU-s | note |
| --- | --- | --- | --- |
| einsum projections to (B, H, T, d_k), `where` mask, `jax.nn.softmax` | 1.12 | 1.97 | the straightforward version |
| + additive mask bias, 1/√d_k folded into q, softmax normalised after A·V | 1.09 | 1.91 | kept |
| fused QKV (one (D, 3D) matmul on all M+T rows, then transposes) | 1.19 | 2.18 | |
| q/k/v kept (B, T, H, d_k), einsums transpose | 1.19 | 2.11 | |
| `rel_pos="table"` ((T, M+T) embedding table, no skew) | 1.19 | 2.04 | kept as an option |
| chunked window attention (chunks of 8/16/32 queries vs M + C keys) | | | attention alone 1.0-1.4x slower than unchunked |
| skew by gather (`take_along_axis`), by dot on zero-padded R, with optimisation barriers | | | attention alone 1.0-1.3x slower |
| σ(x) as ½·tanh(x/2)+½ | | | ≈ 5-10 % on the attention-free part; kept |
| gates: `jnp.split` of the fused products instead of three slices (session 7, AMD EPYC, 2 × 15-25 interleaved rounds beside a niced job) | | | paired median 0.95x the update time, identical loss; kept |
| `jnp.split` of the fused K/V product (same runs) | | | paired median 1.00x; not kept |
| `nn.scan` over the layers (6 layers, d 16, fwd + bwd) | | | compile 5.0 s -> 4.3 s, run time the same: not worth the new parameter layout |
| `jax.checkpoint` per layer (dots_with_no_batch_dims / checkpoint_dots / nothing) | 1.01 / 0.99 / 1.09 | | vs 0.93 without, same process: not kept |
| `default_matmul_precision` float32 / bfloat16 / tensorfloat32 | same | same | no effect on XLA:CPU (identical loss) |
| XLA flags: onednn, xnnpack, vector width 512, fast-math, concurrency scheduler | | | within noise |
| XLA flag: YNN fusions off (`ynn_fusion_type=`), or xnn dots only | 3.0-4.2 | 5.5-6.4 | 3x slower |
| attention replaced by a plain projection (diagnostic) | 0.59 | 1.11 | gates + MLP + LayerNorms alone |
| session 4, one process per variant, 20 interleaved rounds, load ≈ 11: fused QKV kept (B, T, H, d_k) vs this file, each with and without `--xla_cpu_use_onednn=true` | 5.16 / 5.18, oneDNN 5.04 / 5.17 | | paired ratios 0.99-1.02: no difference under load; not kept |
| session 4, same, with PyTorch eager in its own process, load ≈ 10 | JAX 4.05, oneDNN 4.34, fused QKV + oneDNN 3.66, torch 1.99 | | JAX / torch paired median 1.56-2.04 under load (1.9 at load ≈ 1 in session 3) |
| session 13 (AMD EPYC Zen 3, a niced job beside): `--xla_cpu_experimental_ynn_fusion_type` = dot / dot,reduce / dot,eltwise / -reduce, the whole update, one process each, 6 updates | 1.42 / 1.36 / 1.44 / 1.40 | | default 1.43: within noise |
| session 13: custom VJP for softmax · V (the flash-attention backward from the saved probabilities, `dS = P ⊙ (dP − rowsum(dO ⊙ O))`) | | | paired median 0.93x (8 rounds), then 0.99x (16 rounds): not kept |
| session 13: the W_R gradient (`bhtp,bhte->hpe`) direct, or per batch row then summed over B | 4.8 / 4.4-6.3 ms | | of a 1.4 s update: nothing to gain |

Profile (XLA trace, `--xla_cpu_enable_xprof_traceme`, after these changes, per update):
about 0.18 s forward alone but 0.9 s forward + backward: XLA:CPU spends the backward on
transposes for weight gradients (`copy` fusions, ~120 ms), small Eigen batched dots for
`dK = dSᵀQ`, `dV = Wᵀ dO` (~90 ms), the skew's pad / slice (~60 ms) and pads from slicing the
fused gate products (~35 ms), next to ~330 ms of YNN matrix products.

Session 13 profile of the whole update (Adam included, 1.46 s per update, per-op time summed
over 3 updates / 3): YNN fusions (matrix products with their fused element-wise ops) 681 ms,
layout copies (`copy_bitcast` fusions, 151 per update) 207 ms, Eigen dots 160 ms (the W_R
gradient `dot` alone 37 ms, each behind an (H, M + 1, B·T) transpose of the position scores'
gradient, 39 ms), the forward skew's slice 79 ms (16 MB per layer) and its pads 25 ms. The
(B, H, T, M + T) score tensors (16 MB a layer) are what every pass moves: PyTorch takes the skew
and the head split as strided views, XLA:CPU materialises them.
"""


def _median(xs: list[float]) -> float:
    return float(statistics.median(xs))


def _load() -> list[float]:
    return [round(x, 2) for x in os.getloadavg()]


# --------------------------------------------------------------------------------------
# 1. learner
# --------------------------------------------------------------------------------------
def _learner_batch(seed: int = 0):
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(B, T, D_IN)).astype(np.float32)
    resets = rng.random((B, T)) < 0.01
    memory = rng.normal(size=(L, B, M, D)).astype(np.float32)
    valid = np.ones((B, M), bool)
    return x, memory, valid, resets


def _jax_learner(rel_pos: str = "shift", precision: str | None = None, microbatches: int = 1,
                 scan_layers: bool = False):
    """Returns ``(update, forward)`` closures, each running one call to completion.

    ``microbatches`` k > 1: the V-MPO learner's way with ``learner_microbatches=k``
    (:mod:`taskrl.nets.microbatch`): features in k chunks without gradient, the loss's
    gradient with respect to them on the whole batch, then each chunk recomputed and pulled
    back (one forward pass more than k = 1; the V-MPO learner needs that pass anyway, for its
    values)."""
    import jax
    import jax.numpy as jnp
    import optax

    from taskrl.nets.gtrxl import GTrXL
    from taskrl.nets.microbatch import chunked_apply, chunked_vjp

    model = GTrXL(L, D, H, MLP_RATIO, M, rel_pos=rel_pos,  # type: ignore[arg-type]
                  scan_layers=scan_layers)
    x, memory, valid, resets = map(jnp.asarray, _learner_batch())
    params = model.init(jax.random.key(0), x, memory, valid, resets)
    opt = optax.adam(1e-4)

    def loss(p):
        out, _, _ = model.apply(p, x, memory, valid, resets)
        return jnp.mean(out**2)

    def features(p, *a):
        return model.apply(p, *a)[0]

    inputs, axes = (x, memory, valid, resets), (0, 1, 0, 0)

    def grad_chunked(p):
        h = jax.lax.stop_gradient(chunked_apply(features, p, inputs, axes, microbatches))
        value, g_h = jax.value_and_grad(lambda f: jnp.mean(f**2))(h)
        return value, chunked_vjp(features, p, inputs, axes, g_h, microbatches)

    def step(p, s):
        value, grads = (jax.value_and_grad(loss)(p) if microbatches == 1 else grad_chunked(p))
        updates, s = opt.update(grads, s, p)
        return optax.apply_updates(p, updates), s, value

    ctx = jax.default_matmul_precision(precision) if precision else None
    if ctx:
        ctx.__enter__()
    step_jit = jax.jit(step, donate_argnums=(0, 1))
    fwd_jit = jax.jit(loss)
    state = {"p": params, "s": opt.init(params)}
    state["p"], state["s"], _ = jax.block_until_ready(step_jit(state["p"], state["s"]))
    jax.block_until_ready(fwd_jit(state["p"]))
    if ctx:
        ctx.__exit__(None, None, None)

    def update() -> None:
        state["p"], state["s"], value = step_jit(state["p"], state["s"])
        jax.block_until_ready(value)

    def forward() -> None:
        jax.block_until_ready(fwd_jit(state["p"]))

    return update, forward


def _torch_learner():
    """The same GTrXL in PyTorch eager (2 threads): window mask, rel-shift, GRU gates."""
    import torch
    from torch import nn

    torch.set_num_threads(os.cpu_count() or 1)
    torch.manual_seed(0)
    dk = D // H

    class Gate(nn.Module):
        def __init__(self):
            super().__init__()
            self.w = nn.Linear(D, 3 * D, bias=False)
            self.u = nn.Linear(D, 2 * D, bias=False)
            self.ug = nn.Linear(D, D, bias=False)
            self.bg = nn.Parameter(torch.full((D,), 2.0))

        def forward(self, x, y):
            wy, ux = self.w(y), self.u(x)
            r = torch.sigmoid(wy[..., :D] + ux[..., :D])
            z = torch.sigmoid(wy[..., D : 2 * D] + ux[..., D:] - self.bg)
            h = torch.tanh(wy[..., 2 * D :] + self.ug(r * x))
            return x + z * (h - x)

    class Layer(nn.Module):
        def __init__(self):
            super().__init__()
            self.ln1, self.ln2 = nn.LayerNorm(D), nn.LayerNorm(D)
            self.wq, self.wkv = nn.Linear(D, D, bias=False), nn.Linear(D, 2 * D, bias=False)
            self.wr, self.wo = nn.Linear(D, D, bias=False), nn.Linear(D, D, bias=False)
            self.u = nn.Parameter(torch.zeros(H, 1, dk))
            self.v = nn.Parameter(torch.zeros(H, 1, dk))
            self.g1, self.g2 = Gate(), Gate()
            self.mlp = nn.Sequential(nn.Linear(D, MLP_RATIO * D), nn.ReLU(),
                                     nn.Linear(MLP_RATIO * D, D))

        def forward(self, e, mem, bias, phi):
            b, t, _ = e.shape
            k_len = M + t
            h = self.ln1(torch.cat([mem, e], 1))
            q = self.wq(h[:, M:]).view(b, t, H, dk).transpose(1, 2) * dk**-0.5
            kv = self.wkv(h).view(b, k_len, 2, H, dk).permute(2, 0, 3, 1, 4)
            content = (q + self.u * dk**-0.5) @ kv[0].transpose(-1, -2)
            r = self.wr(phi).view(M + 1, H, dk).permute(1, 2, 0)  # (H, dk, M+1)
            rel = (q + self.v * dk**-0.5) @ r  # (B, H, T, M+1)
            padded = torch.nn.functional.pad(rel, (0, k_len - M))
            pos = padded.reshape(b, H, t * (k_len + 1))[..., : t * k_len].view(b, H, t, k_len)
            w = torch.softmax(content + pos + bias, -1)
            o = (w @ kv[1]).transpose(1, 2).reshape(b, t, D)
            y = self.g1(e, torch.relu(self.wo(o)))
            return self.g2(y, self.mlp(self.ln2(y)))

    class Net(nn.Module):
        def __init__(self):
            super().__init__()
            self.ln, self.embed = nn.LayerNorm(D_IN), nn.Linear(D_IN, D)
            self.layers = nn.ModuleList([Layer() for _ in range(L)])

        def forward(self, x, memory, bias, phi):
            e = self.embed(self.ln(x))
            for i, layer in enumerate(self.layers):
                e = layer(e, memory[i], bias, phi)
            return e

    from taskrl.nets.gtrxl import attention_mask, sinusoid_embedding

    x, memory, valid, resets = _learner_batch()
    mask, _ = attention_mask(valid, resets, M)
    bias = torch.from_numpy(np.where(np.asarray(mask), 0.0, -1e30).astype(np.float32)[:, None])
    phi = torch.from_numpy(sinusoid_embedding(np.arange(M, -1, -1), D))
    xt, memt = torch.from_numpy(x), torch.from_numpy(memory)
    net = Net()
    opt = torch.optim.Adam(net.parameters(), lr=1e-4)

    def update() -> None:
        opt.zero_grad(set_to_none=True)
        loss = net(xt, memt, bias, phi).pow(2).mean()
        loss.backward()
        opt.step()

    update()
    return update, torch.__version__


MICRO = "shift, 4 micro-batches"
"""The variant the thesis-size presets train with (``learner_microbatches=4``): the learner's
figure ``learner_seconds_per_update``; ``shift`` is the same update in one batch."""
SCAN = "shift, scanned layers"
"""``shift`` with ``GTrXL(scan_layers=True)``: the scanned layers against the default loop."""

ONEDNN_FLAGS = "--xla_cpu_use_onednn=true"
"""XLA:CPU with oneDNN for dots (and the fusions oneDNN takes), the learner variant that
``taskrl`` users can opt into with ``XLA_FLAGS``."""


def _learner_variants(with_torch: bool, variants: bool) -> dict[str, dict]:
    """Worker specs: ``{name: {"kind": ..., "env": {...}}}``; ``shift`` (default flags) first."""
    out: dict[str, dict] = {
        "shift": {"kind": "shift", "env": {}},
        MICRO: {"kind": "shift-mb4", "env": {}},
        "shift, oneDNN": {"kind": "shift", "env": {"XLA_FLAGS": ONEDNN_FLAGS}},
        SCAN: {"kind": "shift-scan", "env": {}},
    }
    if variants:
        out["table"] = {"kind": "table", "env": {}}
        out["shift, matmul precision float32"] = {"kind": "shift-f32", "env": {}}
    if with_torch:
        out["pytorch eager"] = {"kind": "torch", "env": {}}
    return out


def _worker(kind: str) -> int:
    """One learner in this process: ``ready`` once compiled, then one timed update per stdin
    line (``fwd``: a forward pass), answered with a JSON line ``{"wall", "cpu"}``."""
    if kind == "torch":
        update, version = _torch_learner()
        forward = None
    else:
        rel_pos = "table" if kind == "table" else "shift"
        update, forward = _jax_learner(rel_pos, "float32" if kind == "shift-f32" else None,
                                       4 if kind == "shift-mb4" else 1,
                                       scan_layers=kind == "shift-scan")
        import jax

        version = jax.__version__
    t0 = time.perf_counter()
    update()
    print(json.dumps({"ready": True, "version": version,
                      "first_update_s": time.perf_counter() - t0}), flush=True)
    for line in sys.stdin:
        fn = forward if line.strip() == "fwd" and forward is not None else update
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        print(json.dumps({"wall": time.perf_counter() - t0, "cpu": time.process_time() - c0}),
              flush=True)
    return 0


def bench_learner(repeats: int, with_torch: bool, variants: bool) -> dict:
    """Each variant in its own process (PyTorch's threads in the same process slow XLA down),
    all started first and then timed round-robin, one update each per round, so every variant
    sees the same background load; paired ratios are per round."""
    specs = _learner_variants(with_torch, variants)
    procs: dict[str, subprocess.Popen] = {}
    versions: dict[str, str] = {}
    first: dict[str, float | None] = {}
    try:
        for name, spec in specs.items():
            procs[name] = subprocess.Popen(
                [sys.executable, __file__, "--worker", spec["kind"]],
                stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
                env={**os.environ, **spec["env"]},
            )
            line = procs[name].stdout.readline()  # type: ignore[union-attr]
            if not line.startswith("{"):
                if spec["kind"] == "torch":  # PyTorch not installed: no reference
                    procs.pop(name).kill()
                    continue
                raise RuntimeError(f"learner worker {name!r} failed to start")
            versions[name] = json.loads(line)["version"]
            first[name] = json.loads(line).get("first_update_s")

        def ask(name: str, what: str = "update") -> dict:
            proc = procs[name]
            proc.stdin.write(what + "\n")  # type: ignore[union-attr]
            proc.stdin.flush()  # type: ignore[union-attr]
            return json.loads(proc.stdout.readline())  # type: ignore[union-attr]

        wall: dict[str, list[float]] = {k: [] for k in procs}
        cpu: dict[str, list[float]] = {k: [] for k in procs}
        fwd: list[float] = []
        load_before = _load()
        for _ in range(repeats):
            for name in procs:
                r = ask(name)
                wall[name].append(r["wall"])
                cpu[name].append(r["cpu"])
            fwd.append(ask("shift", "fwd")["wall"])
    finally:
        for proc in procs.values():
            if proc.stdin:
                proc.stdin.close()
            proc.wait(timeout=60)
    out = {
        name: {
            "seconds_per_update": _median(wall[name]),
            "seconds_per_update_min": min(wall[name]),
            "cpu_seconds_per_update": _median(cpu[name]),
            "samples_per_s": B * T / _median(wall[name]),
            "first_update_s": first[name],
            "env": specs[name]["env"],
        }
        for name in procs
    }
    res = {
        "variants": out, "forward_only_seconds": _median(fwd), "repeats": repeats,
        "separate_processes": True,
        "loadavg_before": load_before, "loadavg_after": _load(),
        "torch_version": versions.get("pytorch eager"),
    }
    if "pytorch eager" in out:
        for name in out:
            if name == "pytorch eager":
                continue
            res.setdefault("over_torch_paired_median", {})[name] = _median(
                [a / b for a, b in zip(wall[name], wall["pytorch eager"], strict=True)]
            )
        res["jax_over_torch_seconds"] = (
            out["shift"]["seconds_per_update"] / out["pytorch eager"]["seconds_per_update"]
        )
        res["jax_over_torch_paired_median"] = res["over_torch_paired_median"]["shift"]
        res["micro_over_torch_paired_median"] = res["over_torch_paired_median"][MICRO]
        res["micro_over_one_batch_paired_median"] = _median(
            [a / b for a, b in zip(wall[MICRO], wall["shift"], strict=True)])
    res["scan_over_loop_paired_median"] = _median(
        [a / b for a, b in zip(wall[SCAN], wall["shift"], strict=True)])
    return res


def bench_flags(repeats: int) -> dict:
    out = {}
    for name, env in FLAG_VARIANTS.items():
        cmd = [sys.executable, __file__, "--learner-only", "--repeats", str(repeats)]
        t0 = time.perf_counter()
        proc = subprocess.run(cmd, env={**os.environ, **env}, capture_output=True, text=True,
                              timeout=300, check=False)
        line = [s for s in proc.stdout.splitlines() if s.startswith("{")]
        if proc.returncode != 0 or not line:
            out[name] = {"error": proc.stderr[-500:]}
            continue
        out[name] = {**json.loads(line[-1]), "env": env, "wall_s": time.perf_counter() - t0}
    return out


# --------------------------------------------------------------------------------------
# 3. acting
# --------------------------------------------------------------------------------------
def bench_acting(segments: int) -> dict:
    import jax
    import jax.numpy as jnp

    from taskrl.nets.gtrxl import GTrXL

    model = GTrXL(L, D, H, MLP_RATIO, M)
    rng = np.random.default_rng(1)
    n_steps = segments * T
    obs = rng.normal(size=(n_steps, N_ENVS, D_IN)).astype(np.float32)
    resets = np.zeros((n_steps, N_ENVS), bool)
    for e in range(N_ENVS):  # episodes of 100 steps, staggered across envs
        resets[(np.arange(n_steps) + 7 * e) % 100 == 0, e] = True
    resets[0] = True
    mem0, valid0 = model.initial_memory(N_ENVS)
    params = model.init(jax.random.key(0), jnp.zeros((N_ENVS, T, D_IN)), mem0, valid0,
                        jnp.zeros((N_ENVS, T), bool))
    step = jax.jit(lambda p, *a: model.apply(p, *a, method=GTrXL.step))
    segment = jax.jit(model.apply)

    def run_cached() -> tuple[np.ndarray, list[float]]:
        mem, valid = mem0, valid0
        outs, lat = [], []
        for t in range(n_steps):
            t0 = time.perf_counter()
            out, mem, valid = step(params, obs[t], mem, valid, resets[t])
            outs.append(np.asarray(out))
            lat.append(time.perf_counter() - t0)
        return np.stack(outs), lat

    def run_recompute() -> tuple[np.ndarray, list[float]]:
        mem, valid = mem0, valid0
        buf = np.zeros((N_ENVS, T, D_IN), np.float32)
        rbuf = np.zeros((N_ENVS, T), bool)
        outs, lat = [], []
        for t in range(n_steps):
            i = t % T
            t0 = time.perf_counter()
            buf[:, i], rbuf[:, i] = obs[t], resets[t]
            out, new_mem, new_valid = segment(params, buf, mem, valid, rbuf)
            outs.append(np.asarray(out[:, i]))
            if i == T - 1:  # segment done: the memory moves on, as in the thesis' sampler
                mem, valid = new_mem, new_valid
                buf[:], rbuf[:] = 0.0, False
            lat.append(time.perf_counter() - t0)
        return np.stack(outs), lat

    # warm-up (compiles), then timed runs
    step(params, obs[0], mem0, valid0, resets[0])[0].block_until_ready()
    segment(params, np.zeros((N_ENVS, T, D_IN), np.float32), mem0, valid0,
            np.zeros((N_ENVS, T), bool))[0].block_until_ready()
    load_before = _load()
    out_c, lat_c = run_cached()
    out_r, lat_r = run_recompute()
    mean_c, mean_r = float(np.mean(lat_c)), float(np.mean(lat_r))
    return {
        "n_envs": N_ENVS, "steps": n_steps,
        "cached_ms_per_step_median": 1e3 * _median(lat_c),
        "recompute_ms_per_step_median": 1e3 * _median(lat_r),
        "steps_per_s_cached": N_ENVS / mean_c, "steps_per_s_recompute": N_ENVS / mean_r,
        "speedup_cached_vs_recompute": mean_r / mean_c,
        "max_abs_diff_cached_vs_recompute": float(np.abs(out_c - out_r).max()),
        "loadavg_before": load_before, "loadavg_after": _load(),
    }


# --------------------------------------------------------------------------------------
def _markdown(res: dict) -> str:
    lr, ac = res["learner"], res["acting"]
    torch_note = ""
    if lr.get("torch_version"):
        torch_note = (f", torch {lr['torch_version']} (eager, {res['cpu_count']} threads, "
                      "OMP_WAIT_POLICY=PASSIVE)")
    lines = [
        f"# GTrXL throughput ({res['date']})",
        "",
        (f"`{res['command']}` on {res['cpu_count']} CPU cores; jax {res['versions']['jax']}"
         f"{torch_note}. Load average at start / end: {res['loadavg_start']} / "
         f"{res['loadavg_end']}."),
        "",
        ("Shape: 6 layers, d_model 64, 4 heads, FF 4x, memory 64, segment 64, batch 128, "
         "inputs 64 (thesis 003 App. C). Learner update = jitted value_and_grad of mean(out²) + "
         "Adam. Other CPU-heavy jobs may share the 2 cores: variants are timed interleaved in "
         "one loop, so **ratios within a table are comparable; absolute times depend on the "
         "load**."),
        "",
        ("| learner | s / update (median) | min | CPU-s / update | samples/s | first update "
         "(compile) s |"),
        "| --- | --- | --- | --- | --- | --- |",
    ]
    for name, r in lr["variants"].items():
        first = r.get("first_update_s")
        lines.append(
            f"| {name} | {r['seconds_per_update']:.3f} | {r['seconds_per_update_min']:.3f} | "
            f"{r['cpu_seconds_per_update']:.2f} | {r['samples_per_s']:.0f} | "
            f"{'—' if first is None else f'{first:.1f}'} |"
        )
    met = "met" if res["learner_goal_met"] else "not met"
    torch_s = res.get("torch_eager_seconds_per_update")
    goal = (f"at most PyTorch eager's {torch_s:.3f} s" if torch_s is not None
            else "at most PyTorch eager's time (not measured: no torch)")
    lines += [
        "",
        (f"Forward pass alone (shift): {lr['forward_only_seconds']:.3f} s. Goal: update "
         f"({res.get('learner_variant', 'shift')}, the thesis presets' learner) {goal}: **{met}** ({res['learner_seconds_per_update']:.3f} s). Each variant runs "
         "in its own process, timed round-robin."),
    ]
    if "jax_over_torch_seconds" in lr:
        lines.append(
            f"JAX (one batch) / PyTorch eager, same loop: {lr['jax_over_torch_seconds']:.2f}x "
            f"the time (paired median {lr['jax_over_torch_paired_median']:.2f}x); "
            f"{MICRO} / PyTorch eager: paired median {lr['micro_over_torch_paired_median']:.2f}x, "
            f"/ one batch: {lr['micro_over_one_batch_paired_median']:.2f}x."
        )
    if "scan_over_loop_paired_median" in lr:
        lines.append(f"Layers under `nn.scan` / the same layers as a Python loop (shift, the "
                     f"default): paired median {lr['scan_over_loop_paired_median']:.2f}x the time.")
    if res.get("flags"):
        lines += ["", "| learner, subprocess | s / update | CPU-s | load before |",
                  "| --- | --- | --- | --- |"]
        for name, r in res["flags"].items():
            if "error" in r:
                lines.append(f"| {name} | error | | |")
                continue
            s = r["variants"]["shift"]
            lines.append(f"| {name} | {s['seconds_per_update']:.3f} | "
                         f"{s['cpu_seconds_per_update']:.2f} | {r['loadavg_before']} |")
    cached = (f"| cached memory (`GTrXL.step`) | {ac['cached_ms_per_step_median']:.2f} | "
              f"{ac['steps_per_s_cached']:.0f} |")
    recompute = (f"| recompute the segment each step | {ac['recompute_ms_per_step_median']:.2f} "
                 f"| {ac['steps_per_s_recompute']:.0f} |")
    lines += [
        "",
        f"Acting, {ac['n_envs']} envs, {ac['steps']} steps, host round trip included:",
        "",
        "| acting | ms / step (median) | env steps/s |",
        "| --- | --- | --- |",
        cached,
        recompute,
        "",
        (f"Speed-up {ac['speedup_cached_vs_recompute']:.1f}x (mean latency); the two give the "
         f"same features (max abs diff {ac['max_abs_diff_cached_vs_recompute']:.1e})."),
        "",
        EXPLORATION,
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--quick", action="store_true", help="few repeats, no variants / flags")
    p.add_argument("--repeats", type=int, default=8, help="timed learner updates per variant")
    p.add_argument("--no-torch", action="store_true", help="skip the PyTorch reference")
    p.add_argument("--no-flags", action="store_true", help="skip the XLA-flag subprocesses")
    p.add_argument("--learner-only", action="store_true", help=argparse.SUPPRESS)
    p.add_argument("--worker", help=argparse.SUPPRESS)
    p.add_argument("--out-dir", type=Path, default=RESULTS_DIR)
    args = p.parse_args(argv)

    if os.environ.get("GTRXL_BENCH_ONE_CORE"):
        os.sched_setaffinity(0, {0})
    if args.worker:
        return _worker(args.worker)
    if args.learner_only:
        print(json.dumps(bench_learner(args.repeats, with_torch=False, variants=False)))
        return 0

    import jax

    quick = args.quick
    res: dict = {
        "date": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
        "command": "python benchmarks/gtrxl_throughput.py" + (" " + " ".join(argv or sys.argv[1:])
                                                              if (argv or sys.argv[1:]) else ""),
        "quick": quick, "cpu_count": os.cpu_count(), "loadavg_start": _load(),
        "versions": {"jax": jax.__version__, "numpy": np.__version__,
                     "python": platform.python_version()},
        "shape": {"layers": L, "d_model": D, "heads": H, "mlp_ratio": MLP_RATIO, "memory": M,
                  "segment": T, "batch": B, "d_in": D_IN},
    }
    t_start = time.perf_counter()
    res["learner"] = bench_learner(3 if quick else args.repeats, with_torch=not args.no_torch,
                                   variants=not quick)
    main_v = res["learner"]["variants"][MICRO]
    res["learner_variant"] = MICRO
    res["learner_seconds_per_update"] = main_v["seconds_per_update"]
    res["learner_samples_per_s"] = main_v["samples_per_s"]
    res["learner_one_batch_seconds_per_update"] = (
        res["learner"]["variants"]["shift"]["seconds_per_update"])
    torch_v = res["learner"]["variants"].get("pytorch eager")
    res["torch_eager_seconds_per_update"] = torch_v["seconds_per_update"] if torch_v else None
    onednn = res["learner"]["variants"]["shift, oneDNN"]
    res["learner_onednn_seconds_per_update"] = onednn["seconds_per_update"]
    # Goal (issue 9): the learner at most PyTorch eager's time, same load, separate processes.
    res["learner_goal"] = "learner_seconds_per_update <= torch_eager_seconds_per_update"
    res["learner_goal_met"] = (torch_v is not None
                               and main_v["seconds_per_update"] <= torch_v["seconds_per_update"])
    print(json.dumps(res["learner"], indent=1), flush=True)
    res["acting"] = bench_acting(1 if quick else 3)
    res["acting_steps_per_s_cached"] = res["acting"]["steps_per_s_cached"]
    res["acting_steps_per_s_recompute"] = res["acting"]["steps_per_s_recompute"]
    res["acting_speedup_cached_vs_recompute"] = res["acting"]["speedup_cached_vs_recompute"]
    print(json.dumps(res["acting"], indent=1), flush=True)
    if not (quick or args.no_flags):
        res["flags"] = bench_flags(4)
        print(json.dumps(res["flags"], indent=1), flush=True)
    res["loadavg_end"] = _load()
    res["total_seconds"] = time.perf_counter() - t_start
    name = "gtrxl_throughput" + ("_quick" if quick else "")
    write_results(name, res, _markdown(res), out_dir=args.out_dir)
    print(f"wrote {args.out_dir / name}.json / .md ({res['total_seconds']:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
