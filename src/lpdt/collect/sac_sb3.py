"""One Stable-Baselines3 SAC per task: the reference path (docs/design.md, §4).

Meta-DT's settings: fixed entropy coefficient, two hidden layers of ``hidden`` units,
Adam lr, batch size, γ, τ, ``learning_starts`` random steps, one gradient step per env
step. The actor is copied out every ``checkpoint_every`` env steps (after that step's
update, as in the ensemble path) in the common checkpoint format of
:mod:`lpdt.collect.policy`; a wrapper records the agent's own training episodes.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
import torch

from lpdt.collect.policy import TrainResult
from lpdt.data.storage import Episode


class EpisodeRecorder(gym.Wrapper):
    """Keeps the last ``keep`` finished episodes (state before each action, action, reward)."""

    def __init__(self, env: gym.Env, task_id: int, keep: int) -> None:
        super().__init__(env)
        self.task_id, self.episodes = int(task_id), deque(maxlen=max(keep, 1))
        self.keep = keep
        self._obs: np.ndarray | None = None
        self._cur: tuple[list, list, list] = ([], [], [])

    def reset(self, **kwargs: Any) -> tuple[Any, dict]:
        obs, info = self.env.reset(**kwargs)
        self._obs, self._cur = np.asarray(obs, np.float32), ([], [], [])
        return obs, info

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict]:
        obs, rew, term, trunc, info = self.env.step(action)
        o, a, r = self._cur
        o.append(self._obs)
        a.append(np.asarray(action, np.float32).copy())
        r.append(float(rew))
        self._obs = np.asarray(obs, np.float32)
        if (term or trunc) and self.keep > 0:
            self.episodes.append(Episode(np.asarray(o, np.float32), np.asarray(a, np.float32),
                                         np.asarray(r, np.float32), self.task_id,
                                         last_observation=self._obs.copy(), terminated=bool(term)))
        return obs, rew, term, trunc, info


def sb3_actor_state(model: Any) -> dict[str, torch.Tensor]:
    """SB3 SAC actor weights in the common checkpoint format (``[1, in, out]``)."""
    actor = model.actor
    linears = [m for m in actor.latent_pi if isinstance(m, torch.nn.Linear)]
    if len(linears) != 2:
        raise ValueError(f"expected two hidden layers in the SB3 actor, found {len(linears)}")
    out = {}
    for name, lin in (("l0", linears[0]), ("l1", linears[1]), ("mu", actor.mu), ("log_std", actor.log_std)):
        out[f"{name}.weight"] = lin.weight.detach().cpu().T.unsqueeze(0).clone().contiguous()  # [1, in, out]
        out[f"{name}.bias"] = lin.bias.detach().cpu().unsqueeze(0).clone()  # [1, out]
    return out


def train_sb3(
    family: Any,
    task_id: int,
    steps: int,
    cfg: Any,
    seed: int,
    keep_episodes: int = 100,
    progress: Callable[[int], None] | None = None,
) -> TrainResult:
    """Train SB3 SAC on one task for ``steps`` env steps; ``cfg`` is a CollectConfig."""
    from stable_baselines3 import SAC
    from stable_baselines3.common.callbacks import BaseCallback

    every = int(cfg.checkpoint_every)
    actor: dict[int, dict[str, torch.Tensor]] = {}

    class _Checkpoints(BaseCallback):
        """on_step at timestep s+1 runs before update s+1, so the actor is the one after update s."""

        def __init__(self) -> None:
            super().__init__()
            self.pending = 0

        def _on_step(self) -> bool:
            prev = self.num_timesteps - 1
            if prev > 0 and prev % every == 0:
                actor[prev] = sb3_actor_state(self.model)
            self.pending += 1
            if progress is not None and self.pending >= 10:
                progress(self.pending)
                self.pending = 0
            return True

    env = EpisodeRecorder(family.make_env(int(task_id)), int(task_id), keep_episodes)
    model = SAC(
        "MlpPolicy",
        env,
        learning_rate=cfg.lr,
        buffer_size=max(1, min(int(getattr(cfg, "buffer_size", steps)), steps)),
        learning_starts=cfg.learning_starts,
        batch_size=cfg.batch_size,
        tau=cfg.tau,
        gamma=cfg.gamma,
        train_freq=1,
        gradient_steps=1,
        ent_coef=float(cfg.ent_coef),
        policy_kwargs={"net_arch": [cfg.hidden, cfg.hidden]},
        seed=int(seed),
        device="cpu",
        verbose=0,
    )
    cb = _Checkpoints()
    model.learn(total_timesteps=int(steps), callback=cb, progress_bar=False)
    actor[int(steps)] = sb3_actor_state(model)
    if progress is not None and cb.pending:
        progress(cb.pending)
    low, high = family.action_bounds()
    episodes = list(env.episodes) if keep_episodes > 0 else []
    env.close()
    steps_sorted = sorted(actor)
    return TrainResult([int(task_id)], steps_sorted, actor, {int(task_id): episodes}, low, high)
