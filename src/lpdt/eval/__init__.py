"""Batched rollouts on unseen tasks and prompt strategies."""
