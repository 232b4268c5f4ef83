"""Neural network building blocks (Flax)."""
