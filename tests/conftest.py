"""Shared test fixtures: offline, tiny, odd sizes."""

from __future__ import annotations

import os

import numpy as np
import pytest

os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("TRANSFORMERS_OFFLINE", "1")

from lpdt.data.storage import Episode  # noqa: E402


def make_episodes(tasks, n_eps=3, T=9, obs_dim=5, act_dim=3, seed=0):
    """Episodes whose observation 0 encodes (task, episode, step) = task*1000 + ep*100 + t."""
    rng = np.random.default_rng(seed)
    out = {}
    for task in tasks:
        eps = []
        for e in range(n_eps):
            obs = rng.normal(size=(T, obs_dim)).astype(np.float32)
            obs[:, 0] = task * 1000 + e * 100 + np.arange(T)
            acts = rng.uniform(-1, 1, size=(T, act_dim)).astype(np.float32)
            rew = rng.normal(size=T).astype(np.float32)
            eps.append(Episode(observations=obs, actions=acts, rewards=rew, task_id=task))
        out[task] = eps
    return out


@pytest.fixture
def episodes_factory():
    return make_episodes
