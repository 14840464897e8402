"""Losses, optimiser groups, schedule, the training loop and checkpoints."""
