"""Agents: one folder per algorithm (networks.py, losses.py, agent.py apart)."""
