"""Option-Critic for continuous actions (Bacon, Harb and Precup 2017), the thesis 001 §2.6
comparison (Fig 2.5 / 2.6): Gaussian intra-option policies, sigmoid terminations, an ε-greedy
policy over options on Q_Ω; training loop in :mod:`taskrl.trainers.option_critic`."""

from taskrl.agents.option_critic.hyperparams import OptionCriticHyperparams

__all__ = ["OptionCriticHyperparams"]
