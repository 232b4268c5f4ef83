"""``taskrl.agents.state.shared_functions``: agents with equal settings share their jitted
functions, and the shared cache keeps no agent's parameters alive (every jitted agent: SAC,
TD3, PPO, V-MPO, HiPPO, Option-Critic, the DIAYN discriminator use it)."""

from __future__ import annotations

import gc
import weakref

import jax
import numpy as np

from taskrl.agents.diayn.discriminator import Discriminator
from taskrl.agents.sac import SACAgent, SACHyperparams
from taskrl.agents.td3 import TD3Agent, TD3Hyperparams

HIDDEN = (8,)


def _leaf_ref(agent: object) -> weakref.ref:
    """A weak reference to one parameter array of ``agent``'s state."""
    return weakref.ref(jax.tree_util.tree_leaves(agent.state)[0])  # type: ignore[attr-defined]


def test_equal_settings_share_functions_and_other_settings_do_not() -> None:
    a = SACAgent(3, 2, 1, SACHyperparams(hidden=HIDDEN), seed=0)
    b = SACAgent(3, 2, 1, SACHyperparams(hidden=HIDDEN), seed=1)
    c = SACAgent(3, 2, 1, SACHyperparams(hidden=HIDDEN, lr=1e-4), seed=0)
    t = TD3Agent(3, 2, 1, TD3Hyperparams(hidden=HIDDEN), seed=0)
    assert a._update_many is b._update_many and a._value is b._value
    assert a._update_many is not c._update_many  # another learning rate, another program
    assert t._update_many is not a._update_many  # another class, same key
    assert a.group_functions("map") is b.group_functions("map")
    assert a.group_functions("map") is not a.group_functions("vmap")
    # Equal settings, different seeds: different parameters from the one shared initialiser.
    assert any(not np.array_equal(x, y) for x, y in zip(a.state_leaves(), b.state_leaves(),
                                                        strict=True))


def test_the_cache_keeps_no_agent_state_alive() -> None:
    # Settings no other test uses, so these agents are the ones that fill the cache.
    sac = SACAgent(3, 2, 1, SACHyperparams(hidden=(7,)), seed=0)
    sac.group_functions("vmap")  # the vectorised trainer's functions are shared the same way
    disc = Discriminator(2, 4, (7,), 1e-3, seed=0)
    refs = [_leaf_ref(sac), _leaf_ref(disc)]
    assert all(r() is not None for r in refs)
    del sac, disc
    gc.collect()
    assert [r() for r in refs] == [None, None]
