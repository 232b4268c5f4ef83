"""Discrete action spaces: the categorical maths, the DiscreteBox wrapper, PPO's categorical
policy (sampling, log-probabilities, argmax) and PPO learning CartPole-v1."""

from __future__ import annotations

import gymnasium as gym
import jax.numpy as jnp
import numpy as np
import pytest

from taskrl.agents.ppo.agent import PPOAgent
from taskrl.agents.ppo.hyperparams import PPOHyperparams
from taskrl.distributions import categorical_entropy, categorical_kl, categorical_log_prob
from taskrl.errors import TaskRLError
from taskrl.tasks.discrete import DiscreteActions, DiscreteBox, discrete_actions
from taskrl.tasks.registry import make_env


def test_categorical_maths_against_a_hand_computed_case():
    logits = jnp.array([[0.0, np.log(3.0)], [np.log(2.0), np.log(2.0)]])  # p = (¼, ¾), (½, ½)
    np.testing.assert_allclose(categorical_log_prob(jnp.array([1.0, 0.0]), logits),
                               [np.log(0.75), np.log(0.5)], rtol=1e-6)
    h = -(0.25 * np.log(0.25) + 0.75 * np.log(0.75))
    np.testing.assert_allclose(categorical_entropy(logits), [h, np.log(2)], rtol=1e-6)
    kl = 0.25 * np.log(0.25 / 0.5) + 0.75 * np.log(0.75 / 0.5)
    np.testing.assert_allclose(categorical_kl(logits[0], logits[1]), kl, rtol=1e-6)
    assert float(categorical_kl(logits[0], logits[0])) == pytest.approx(0.0, abs=1e-7)


def test_discrete_env_acts_on_a_one_index_box():
    env = make_env("CartPole-v1")
    assert isinstance(env, DiscreteActions) and discrete_actions(env.action_space) == 2
    space = env.action_space
    assert isinstance(space, DiscreteBox) and space.shape == (1,)
    assert (space.low[0], space.high[0]) == (0.0, 1.0)
    assert env.action(np.array([0.7], np.float32)) == 1
    assert env.action(np.array([-3.0], np.float32)) == 0  # clipped to the range
    space.seed(0)
    assert {int(space.sample()[0]) for _ in range(50)} == {0, 1}
    shifted = DiscreteActions(gym.make("CartPole-v1"))
    shifted.env.action_space = gym.spaces.Discrete(3, start=-1)  # (a start other than 0)
    shifted.action_space = DiscreteBox(3, start=-1)
    assert shifted.action(np.array([-1.2])) == -1 and shifted.action(np.array([0.9])) == 1
    assert discrete_actions(gym.spaces.Box(-1, 1, (2,))) is None


def test_categorical_ppo_samples_its_probabilities_and_acts_by_argmax():
    agent = PPOAgent(4, 1, PPOHyperparams(policy_hidden=(8,), value_hidden=(8,)), seed=0,
                     n_actions=3)
    obs = np.tile(np.array([[0.3, -1.0, 2.0, 0.5]], np.float32), (20_000, 1))
    logits, logp, _ = (np.asarray(x) for x in agent._forward(agent.state, obs[:1]))
    probs = np.exp(logp[0])
    actions, log_probs, _values = agent.act(obs, np.random.default_rng(0))
    assert actions.shape == (20_000, 1) and set(np.unique(actions)) <= {0.0, 1.0, 2.0}
    freq = np.bincount(actions[:, 0].astype(int), minlength=3) / len(actions)
    np.testing.assert_allclose(freq, probs, atol=0.015)
    np.testing.assert_allclose(log_probs, logp[0][actions[:, 0].astype(int)], rtol=1e-6)
    assert agent.act_deterministic(obs[:2]).tolist() == [[float(np.argmax(logits[0]))]] * 2
    with pytest.raises(ValueError, match="one action index"):
        PPOAgent(4, 2, PPOHyperparams(), seed=0, n_actions=3)


def test_ppo_solves_cartpole():
    """ppo-cartpole (rl-zoo settings) at 20k env steps: the deterministic policy holds the
    pole for CartPole's 195-step "solved" threshold on the 5 evaluation episodes."""
    from dataclasses import replace

    from taskrl.presets import get_preset
    from taskrl.trainers.ppo import PPOTrainer

    cfg = replace(get_preset("ppo-cartpole"), total_steps=20_000).validate()
    with PPOTrainer(cfg) as trainer:
        while trainer.env_steps < cfg.total_steps:
            trainer.train_loop()
        result = trainer.evaluate()
    assert result["eval_return"] >= 195, result


def test_off_policy_agents_refuse_a_discrete_space_in_one_line():
    from dataclasses import replace

    from taskrl.config import GHConfig
    from taskrl.trainers.hindsight import HindsightTrainer

    cfg = replace(GHConfig(), env="CartPole-v1", relabeler="none").validate()
    with pytest.raises(TaskRLError, match="SAC and TD3 act in continuous") as err:
        HindsightTrainer(cfg)
    assert "\n" not in str(err.value)


def test_vmpo_solves_cartpole_with_a_categorical_policy():
    """vmpo-cartpole at 20k env steps: the argmax policy holds the pole for the 195-step
    threshold (one KL bound, Song et al. 2019)."""
    from dataclasses import replace

    from taskrl.presets import get_preset
    from taskrl.trainers.vmpo import VMPOTrainer

    cfg = replace(get_preset("vmpo-cartpole"), total_steps=20_000).validate()
    trainer = VMPOTrainer(cfg)
    try:
        while trainer.env_steps < cfg.total_steps:
            metrics = trainer.train_loop()
        result = trainer.evaluate()
    finally:
        trainer.close()
    assert metrics["kl_cov"] == 0.0 and "policy_entropy" in metrics
    assert result["eval_return"] >= 195, result
