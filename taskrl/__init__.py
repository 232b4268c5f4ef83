"""taskrl: multi-task and meta reinforcement learning."""

__version__ = "0.1.0"
