"""Array helpers every learner shares: returns-to-go, state normalisation, numpy -> torch.

State normalisation (:class:`StateNorm`) is computed from the training tasks' episodes only and stored in a
run's ``run.json``; every method's sampler and policy applies it the same way.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import torch

from lpdt.data.storage import Episode


def returns_to_go(rewards: np.ndarray) -> np.ndarray:
    """Undiscounted return-to-go ``R_t = sum_{i >= t} r_i`` of one episode, ``[T]``."""
    return np.cumsum(rewards[::-1], dtype=np.float64)[::-1].astype(np.float32)


@dataclass(frozen=True)
class StateNorm:
    """State normalisation statistics — computed from *training* tasks only."""

    mean: np.ndarray  # [obs_dim]
    std: np.ndarray  # [obs_dim]

    @classmethod
    def from_episodes(cls, episodes: Mapping[int, Sequence[Episode]], eps: float = 1e-6) -> StateNorm:
        obs = np.concatenate([ep.observations for eps_ in episodes.values() for ep in eps_], axis=0)
        return cls(obs.mean(0).astype(np.float32), (obs.std(0) + eps).astype(np.float32))

    def apply(self, obs: np.ndarray) -> np.ndarray:
        """Normalised observations ``(obs - mean) / std``, any leading shape ``[..., obs_dim]``."""
        return (obs - self.mean) / self.std

    def to_dict(self) -> dict[str, list[float]]:
        return {"mean": self.mean.tolist(), "std": self.std.tolist()}

    @classmethod
    def from_dict(cls, d: Mapping[str, Sequence[float]]) -> StateNorm:
        return cls(np.asarray(d["mean"], np.float32), np.asarray(d["std"], np.float32))


def to_torch(batch: Mapping[str, np.ndarray], device: torch.device | str) -> dict[str, torch.Tensor]:
    """A batch of arrays as tensors on ``device`` (contiguous copies where needed); every sampler's and
    policy's numpy -> torch step."""
    return {k: torch.from_numpy(np.ascontiguousarray(v)).to(device) for k, v in batch.items()}


