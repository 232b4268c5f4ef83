"""The off-policy agent interface the hindsight trainer uses (thesis 001, Algorithm 3).

Any agent that implements :class:`OffPolicyAgent` and registers in
:data:`taskrl.registry.AGENTS` (trait ``hyperparams``: its settings dataclass, a subclass of
:class:`OffPolicyHyperparams`) trains with every relabeler on every task family:
``agent=sac`` or ``agent=td3`` in a hindsight config. The relabelers see only ``value``.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Any, Protocol

import numpy as np


@dataclass(frozen=True)
class OffPolicyHyperparams:
    """Settings every off-policy agent shares (the hindsight config inherits them)."""

    hidden: tuple[int, ...] = (256, 256)
    """Hidden layer widths of the policy and of each Q network."""
    gamma: float = 0.99
    """Discount factor γ of the Bellman backup."""
    tau: float = 5e-3
    """Polyak coefficient of the target networks."""
    lr: float = 3e-3
    """Adam learning rate of every network (and of SAC's temperature)."""
    rlkit_init: bool = False
    """Initialise the networks as rlkit (the Generalized Hindsight code) does: hidden weights
    U(±1/√width), hidden biases 0.1, output layer U(±1e-3) for the SAC policy and U(±3e-3)
    for Q and the TD3 policy (:class:`taskrl.nets.mlp.MLP`); false: Flax's defaults
    (LeCun-normal weights, zero biases), unless ``torch_init``."""
    torch_init: bool = False
    """Initialise every layer as ``torch.nn.Linear`` does (Stable-Baselines3's nets): weights
    and biases U(±1/√fan_in), a third of Flax's weight variance. Not with ``rlkit_init``."""
    bf16_matmul: bool = False
    """Compute the network layers in bfloat16 (parameters, optimiser and losses stay float32).
    On this project's CPU XLA runs bf16 matmuls no faster than float32 (no AMX path;
    benchmarks/gh_vectorized.py measures it), so it is off by default."""

    def init_scheme(self) -> str:
        """The networks' initialisation (:data:`taskrl.nets.mlp.INIT_SCHEMES`)."""
        if self.rlkit_init and self.torch_init:
            raise ValueError("rlkit_init and torch_init are both set; choose one")
        return "rlkit" if self.rlkit_init else "torch" if self.torch_init else "flax"

    def compute_dtype(self) -> Any:
        """The layers' computation dtype: bfloat16 with ``bf16_matmul``, else None (float32)."""
        import jax.numpy as jnp

        return jnp.bfloat16 if self.bf16_matmul else None


class OffPolicyAgent(Protocol):
    """What the hindsight trainer and the relabelers call.

    Shapes: ``obs (B, obs_dim)``, ``task (B, task_dim)``; batches are dicts of ``obs``,
    ``actions``, ``rewards``, ``next_obs``, ``terminated``, ``tasks`` with leading ``(B,)``
    (``update``) or ``(n_updates, B)`` (``update_many``, one XLA call). Actions are in
    [-1, 1]; exploration noise comes from the caller's numpy RNG, so the run state is
    checkpointable."""

    def act(self, obs: np.ndarray, task: np.ndarray, rng: np.random.Generator | None = None,
            deterministic: bool = False) -> np.ndarray: ...

    def update(self, batch: dict[str, np.ndarray]) -> dict[str, float]: ...

    def update_many(self, batches: dict[str, np.ndarray]) -> dict[str, float]: ...

    def value(self, obs: np.ndarray, task: np.ndarray) -> np.ndarray:
        """V(s, z) = min_i Q_i(s, π_det(s, z), z) (thesis 001, Eq. 3.8), ``(B,)``."""
        ...

    def state_leaves(self) -> list[np.ndarray]: ...

    def load_state_leaves(self, leaves: list[np.ndarray]) -> None: ...


class JittedOffPolicyAgent:
    """What SAC and TD3 share: the state as a flat list of arrays, ``update`` as a one-batch
    ``update_many``, and jitted functions compiled once per shapes and settings for every
    instance (:func:`~taskrl.agents.state.shared_functions`, as PPO, HiPPO and V-MPO do).
    Subclasses call :meth:`_setup` with their settings key."""

    state: Any
    stochastic_critic_policy: bool = True
    """Whether the critic estimates the value of the stochastic behaviour policy (SAC: soft Q
    of π) or of the deterministic one (TD3: Q of μ, exploration noise aside); a Monte-Carlo
    check of :meth:`value` follows the same policy (:mod:`taskrl.analysis.value_error`)."""
    _update_many: Any
    _policy_out: Any
    """Jitted ``(actor params, obs, task) -> policy outputs``; :meth:`act_from` makes actions."""
    _value: Any
    _jit_key: tuple[Any, ...]

    def _setup(self, key: tuple[Any, ...], seed: int) -> None:
        """Share (or build) the jitted initialiser, ``update_many``, policy network and
        V(s, z) of every agent of this class with settings ``key`` (everything the functions
        read from the agent), then initialise ``state`` from ``seed``."""
        import jax

        from taskrl.agents.state import jit_init, shared_functions

        self._jit_key = key
        init, self._update_many, self._policy_out, self._value = shared_functions(
            self, key, lambda t: (jit_init(t._init_state), jax.jit(t._update_many_impl),
                                  jax.jit(t.policy.apply), jax.jit(t._value_impl)))
        self.state = init(seed)

    def act(self, obs: np.ndarray, task: np.ndarray, rng: np.random.Generator | None = None,
            deterministic: bool = False) -> np.ndarray:
        return self.act_from(self._policy_out(self.state.actor, obs, task), rng, deterministic)

    def act_from(self, outputs: Any, rng: np.random.Generator | None = None,
                 deterministic: bool = False) -> np.ndarray:
        raise NotImplementedError

    # ---- many seeds in one program (taskrl.trainers.hindsight_vectorized) -------------
    def group_functions(self, seed_axis: str = "auto") -> tuple[Any, Any]:
        """Jitted functions over a stack of agent states with a leading seed axis ``S``
        (thesis 001 Algorithm 3 line 10 for S seeds in one XLA call), shared by every agent
        with the same settings:

        - ``update(states, batches, active) -> (states, metrics)``: ``update_many`` of every
          seed; batches ``(S, n_updates, B, ...)``, ``active (S,)`` bool (seeds with False
          keep their state and report zeros; their batches may be anything finite); metrics
          ``(S,)`` each;
        - ``policy_out(actors, obs (S, B, obs_dim), task (S, B, task_dim))``: the policy
          network's outputs with a leading ``S`` (:meth:`act_from` of each seed's slice).

        ``seed_axis``: ``vmap`` (``jax.vmap`` over the seeds: one batched program), ``map``
        (``lax.map``: the single-seed program in a loop inside the one XLA call; inactive
        seeds skipped) or ``auto``: ``map`` on CPU, ``vmap`` on GPU / TPU. Which is faster on
        a CPU depends on the CPU (benchmarks/gh_vectorized.py): the vectorised hindsight
        trainer times both instead (:mod:`taskrl.trainers.hindsight_vectorized`)."""
        import jax
        import jax.numpy as jnp

        from taskrl.agents.state import shared_functions

        if seed_axis == "auto":
            seed_axis = "map" if jax.default_backend() == "cpu" else "vmap"
        if seed_axis not in ("vmap", "map"):
            raise ValueError(f"seed_axis must be auto, vmap or map, got {seed_axis!r}")

        def build(template: Any) -> tuple[Any, Any]:
            impl, policy_apply = template._update_many_impl, template.policy.apply

            def keep(flag: jax.Array, n: Any, o: Any) -> Any:
                return jax.tree_util.tree_map(
                    lambda a, b: jnp.where(flag.reshape((-1,) + (1,) * (a.ndim - 1)), a, b), n, o)

            def update_vmap(states: Any, batches: Any, active: Any) -> tuple[Any, Any]:
                new, metrics = jax.vmap(impl)(states, batches)
                return keep(active, new, states), metrics

            def update_map(states: Any, batches: Any, active: Any) -> tuple[Any, Any]:
                shapes = jax.eval_shape(impl, jax.tree_util.tree_map(lambda x: x[0], states),
                                        jax.tree_util.tree_map(lambda x: x[0], batches))

                def skip(state: Any, batch: Any) -> tuple[Any, Any]:
                    return state, jax.tree_util.tree_map(
                        lambda m: jnp.zeros(m.shape, m.dtype), shapes[1])

                def one(args: Any) -> tuple[Any, Any]:
                    state, batch, flag = args
                    return jax.lax.cond(flag, impl, skip, state, batch)

                return jax.lax.map(one, (states, batches, active))

            def policy_map(actors: Any, obs: Any, task: Any) -> Any:
                return jax.lax.map(lambda a: policy_apply(*a), (actors, obs, task))

            if seed_axis == "vmap":
                return jax.jit(update_vmap), jax.jit(jax.vmap(policy_apply))
            return jax.jit(update_map), jax.jit(policy_map)

        return shared_functions(self, (*self._jit_key, "group", seed_axis), build)  # type: ignore[return-value]

    def state_leaves(self) -> list[np.ndarray]:
        """The agent state as a flat list of arrays (for checkpoints; no pickle)."""
        from taskrl.agents.state import state_to_leaves

        return state_to_leaves(self.state)

    def load_state_leaves(self, leaves: list[np.ndarray]) -> None:
        from taskrl.agents.state import state_from_leaves

        self.state = state_from_leaves(self.state, leaves)

    def update(self, batch: dict[str, np.ndarray]) -> dict[str, float]:
        """One update on ``batch`` (fields ``(B, ...)``); returns scalar metrics."""
        return self.update_many({k: v[None] for k, v in batch.items()})

    def update_many(self, batches: dict[str, np.ndarray]) -> dict[str, float]:
        """Sequential updates on ``batches`` (fields ``(n_updates, B, ...)``) in one XLA call;
        returns the metrics averaged over the updates."""
        self.state, metrics = self._update_many(self.state, batches)
        return {k: float(v) for k, v in metrics.items()}


def make_offpolicy_agent(name: str, obs_dim: int, act_dim: int, task_dim: int, config: Any,
                         seed: int) -> OffPolicyAgent:
    """The registered agent ``name`` with its settings taken from ``config`` (which inherits
    the agent's hyperparameter dataclass, e.g. :class:`taskrl.config.GHConfig`)."""
    from taskrl.registry import AGENTS

    entry = AGENTS.get(name)
    hp_cls = entry.trait("hyperparams")
    hp = hp_cls(**{f.name: getattr(config, f.name) for f in fields(hp_cls)})
    return entry.factory(obs_dim, act_dim, task_dim, hp, seed=seed)
