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


@pytest.fixture(scope="session")
def lm_dirs(tmp_path_factory):
    """Tiny GPT-2 and Llama causal LMs saved as local folders (odd sizes, no download)."""
    import torch
    from transformers import GPT2Config, GPT2LMHeadModel, LlamaConfig, LlamaForCausalLM

    root = tmp_path_factory.mktemp("lms")
    torch.manual_seed(123)
    gpt2 = GPT2LMHeadModel(
        GPT2Config(n_embd=24, n_head=3, n_layer=2, vocab_size=37, n_positions=64, bos_token_id=0, eos_token_id=0)
    )
    gpt2.save_pretrained(root / "gpt2")
    llama = LlamaForCausalLM(
        LlamaConfig(
            hidden_size=24,
            intermediate_size=40,
            num_hidden_layers=2,
            num_attention_heads=3,
            num_key_value_heads=1,
            vocab_size=37,
            max_position_embeddings=64,
        )
    )
    llama.save_pretrained(root / "llama")
    return {"gpt2": root / "gpt2", "llama": root / "llama"}


