"""Shared test fixtures: offline, tiny, odd sizes."""

from __future__ import annotations

import contextlib
import os

import numpy as np
import pytest

os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("TRANSFORMERS_OFFLINE", "1")


def pytest_configure(config):
    """Under pytest-xdist (`make test` runs `-n auto`), one torch thread a worker: n workers at torch's default of
    one thread per core would put n threads on each core, the oversubscription that made two two-thread sweep cells
    on 2 cores 4-5x slower than one-thread ones (docs/results.md, Speed)."""
    if os.environ.get("PYTEST_XDIST_WORKER"):
        import torch

        torch.set_num_threads(1)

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




class FakeStore:
    """In-memory stand-in for the Minari storage of point_robot-shaped data, per quality.

    It honours ``quality`` and ``ratio`` exactly as ``lpdt.data.storage.load_episodes`` does
    (a ``ratio_count`` prefix), so configs reach the sampler as they would with real data;
    ``tests/train/test_loop.py`` also runs ``make_sampler`` on real Minari files.
    """

    QUALITY_SEEDS = {"expert": 0, "medium": 1, "mixed": 2, "replay": 3}

    def __init__(self, n_tasks: int = 50, n_eps: int = 2, T: int = 20) -> None:
        self.by_quality = {}
        for q, seed in self.QUALITY_SEEDS.items():
            eps = make_episodes(list(range(n_tasks)), n_eps=n_eps, T=T, obs_dim=2, act_dim=2, seed=seed)
            for e in (e for es in eps.values() for e in es):
                e.actions[:] = np.clip(e.actions, -0.1, 0.1)
            self.by_quality[q] = eps
        self.prompts = make_episodes(list(range(n_tasks)), n_eps=2, T=T, obs_dim=2, act_dim=2, seed=9)
        self.calls = []

    def load_episodes(self, data_dir, family, quality, tasks, ratio=1.0, verify=True):
        from lpdt.data.storage import ratio_count

        self.calls.append((quality, ratio))
        eps = self.by_quality[quality]
        return {int(t): eps[int(t)][: ratio_count(len(eps[int(t)]), ratio)] for t in tasks}

    def load_prompts(self, data_dir, family, tasks):
        return {int(t): self.prompts[int(t)] for t in tasks}


@pytest.fixture
def fake_data(monkeypatch):
    """point_robot-shaped synthetic data for every task and quality, without running collection."""
    import lpdt.train.loop as loop

    store = FakeStore()
    monkeypatch.setattr(loop, "load_episodes", store.load_episodes)
    monkeypatch.setattr(loop, "load_prompts", store.load_prompts)
    return store


def point_episodes(tasks, n_eps=3, T=10, seed=0):
    """Point-robot-shaped episodes at Point-robot's scale (positions ~1, actions in ±0.1, rewards ~-1)."""
    rng = np.random.default_rng(seed)
    out = {}
    for t in tasks:
        eps = []
        for _ in range(n_eps):
            obs = rng.normal(0, 0.5, (T, 2)).astype(np.float32)
            eps.append(Episode(obs, rng.uniform(-0.1, 0.1, (T, 2)).astype(np.float32),
                               -np.abs(rng.normal(1, 0.2, T)).astype(np.float32), int(t),
                               last_observation=rng.normal(0, 0.5, 2).astype(np.float32)))
        out[int(t)] = eps
    return out


@pytest.fixture
def point_data(monkeypatch):
    """Point-robot-shaped episodes at Point-robot's scale for every task, patched into training and evaluation."""
    import lpdt.eval.evaluate as ev
    import lpdt.train.loop as loop

    eps, prompts = point_episodes(range(50)), point_episodes(range(50), n_eps=2, seed=9)
    monkeypatch.setattr(loop, "load_episodes", lambda d, f, q, ts, r=1.0: {int(t): eps[int(t)] for t in ts})
    monkeypatch.setattr(loop, "load_prompts", lambda d, f, ts: {int(t): prompts[int(t)] for t in ts})
    monkeypatch.setattr(loop, "check_task_params", lambda *a, **k: None)
    monkeypatch.setattr(ev, "load_prompts", lambda d, f, ts: {int(t): prompts[int(t)] for t in ts})
    monkeypatch.setattr(ev, "check_task_params", lambda *a, **k: None)
    return eps, prompts


@contextlib.contextmanager
def lock_held_elsewhere(path):
    """Hold :func:`lpdt.utils.exclusive_lock` on ``path`` from another process for the block."""
    import subprocess
    import sys

    code = ("import sys, time; from lpdt.utils import exclusive_lock\n"
            "with exclusive_lock(sys.argv[1]):\n    print('held', flush=True); time.sleep(120)\n")
    p = subprocess.Popen([sys.executable, "-c", code, str(path)], stdout=subprocess.PIPE, text=True)
    try:
        assert p.stdout.readline().strip() == "held"
        yield p.pid
    finally:
        p.kill()
        p.wait()
