"""Meta-DT (Wang et al., NeurIPS 2024) inside lpdt: world model, task representation, complementary prompt.

Reading order (the whole method; docs/fidelity.md lists where it departs from NJU-RL/Meta-DT):

- :class:`ContextEncoder` — z_t = f(the h transitions (s, a, r) before step t): per-input
  Linear+ReLU embeddings, a GRU, a linear read-out of its last state (zeros before the episode starts);
- :class:`WorldModel` — the encoder plus a decoder that predicts the reward from (s, a, s', z) (as
  Meta-DT's ``RewardDecoder``) and the next state from (s, a, z) (its ``StateDecoder``); trained first,
  alone, on the training tasks' transitions (``worldmodel.py``), then frozen;
- :class:`MetaDT` — Prompt-DT's model (any backbone) whose *trajectory* state token embeds
  ``cat(W s_t, z_t)`` (Meta-DT's ``embed_state(cat(state_encoder(s), context))``); the prompt keeps the
  plain (R, s, a) embeddings; no prompt keys in the batch = no prompt tokens (zero-shot, warm-up);
- :func:`step_errors` / :func:`segment_scores` / :func:`select_start` — the complementary prompt: the
  K*-step window of an episode where the world model's prediction error is largest.

Histories: every trajectory step t carries ``hist_states [.., h, obs]``, ``hist_actions [.., h, act]``,
``hist_rewards [.., h, 1]`` — steps t-h .. t-1 of its own episode, left-padded with zeros (normalised
states). The sampler (``sampler.py``) and the policy (``policy.py``) build them with
the same offsets (:func:`history_offsets`).
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from lpdt.config import ModelConfig
from lpdt.methods.dt.prompt_dt import PromptDT, StepEmbedding
from lpdt.methods.metadt.config import MetaDTConfig


def history_offsets(horizon: int) -> np.ndarray:
    """Offsets ``[h]`` of the h steps before t: ``-h, ..., -1``."""
    return np.arange(-int(horizon), 0)


class ContextEncoder(nn.Module):
    """h transitions (s, a, r) -> a task representation z ``[.., context_dim]`` (GRU over time)."""

    def __init__(self, obs_dim: int, act_dim: int, context_dim: int, hidden: int) -> None:
        super().__init__()
        self.state = nn.Sequential(nn.Linear(obs_dim, context_dim), nn.ReLU())
        self.action = nn.Sequential(nn.Linear(act_dim, context_dim), nn.ReLU())
        self.reward = nn.Sequential(nn.Linear(1, context_dim), nn.ReLU())
        self.gru = nn.GRU(3 * context_dim, hidden, batch_first=True)
        self.out = nn.Linear(hidden, context_dim)
        for name, p in self.gru.named_parameters():  # Meta-DT's init: orthogonal weights, zero biases
            nn.init.orthogonal_(p) if "weight" in name else nn.init.zeros_(p)

    def forward(self, states: torch.Tensor, actions: torch.Tensor, rewards: torch.Tensor) -> torch.Tensor:
        """``states [*, h, obs]``, ``actions [*, h, act]``, ``rewards [*, h, 1]`` -> ``z [*, context_dim]``."""
        lead, h = states.shape[:-2], states.shape[-2]
        x = torch.cat([self.action(actions), self.state(states), self.reward(rewards)], dim=-1)  # [*, h, 3c]
        out, _ = self.gru(x.reshape(-1, h, x.shape[-1]))  # [N, h, hidden]
        return self.out(out[:, -1]).reshape(*lead, -1)  # [*, context_dim]


def _mlp(inp: int, hidden: int, out: int) -> nn.Sequential:
    """Meta-DT's decoder MLP: two ReLU hidden layers."""
    return nn.Sequential(nn.Linear(inp, hidden), nn.ReLU(), nn.Linear(hidden, hidden), nn.ReLU(),
                         nn.Linear(hidden, out))


class WorldModel(nn.Module):
    """Context encoder + decoder: reward from (s, a, s', z), next state from (s, a, z)."""

    def __init__(self, obs_dim: int, act_dim: int, cfg: MetaDTConfig) -> None:
        super().__init__()
        c, h = cfg.context_dim, cfg.context_hidden
        self.horizon = cfg.horizon
        self.encoder = ContextEncoder(obs_dim, act_dim, c, h)
        self.dec_state = nn.Sequential(nn.Linear(obs_dim, c), nn.ReLU())  # shared by s and s' (Meta-DT)
        self.dec_action = nn.Sequential(nn.Linear(act_dim, c), nn.ReLU())
        self.reward_head = _mlp(4 * c, h, 1)
        self.next_state_head = _mlp(3 * c, h, obs_dim)

    def encode(self, batch: dict[str, torch.Tensor]) -> torch.Tensor:
        """z from a batch's histories ``hist_* [*, h, ...]`` -> ``[*, context_dim]``."""
        return self.encoder(batch["hist_states"], batch["hist_actions"], batch["hist_rewards"])

    def decode(
        self, states: torch.Tensor, actions: torch.Tensor, next_states: torch.Tensor, z: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Predicted reward ``[*]`` and next state ``[*, obs]`` (states normalised)."""
        hs, ha, hn = self.dec_state(states), self.dec_action(actions), self.dec_state(next_states)
        reward = self.reward_head(torch.cat([hs, ha, hn, z], dim=-1))[..., 0]  # [*]
        nxt = self.next_state_head(torch.cat([hs, ha, z], dim=-1))  # [*, obs]
        return reward, nxt

    def forward(self, batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """Transition batch (``states, actions, next_states [*, ..]``, ``hist_*``) -> predictions and z."""
        z = self.encode(batch)
        reward, nxt = self.decode(batch["states"], batch["actions"], batch["next_states"], z)
        return {"reward": reward, "next_state": nxt, "z": z}


def world_model_loss(
    out: dict[str, torch.Tensor], batch: dict[str, torch.Tensor], state_weight: float
) -> tuple[torch.Tensor, dict[str, float]]:
    """Reward MSE + ``state_weight`` · next-state MSE (per state dimension) and its parts."""
    r = ((out["reward"] - batch["rewards"]) ** 2).mean()
    s = ((out["next_state"] - batch["next_states"]) ** 2).mean()
    loss = r + state_weight * s
    return loss, {"wm_loss": float(loss.detach()), "wm_reward_mse": float(r.detach()),
                  "wm_state_mse": float(s.detach())}


@torch.inference_mode()
def step_errors(world: WorldModel, batch: dict[str, torch.Tensor], state_weight: float) -> torch.Tensor:
    """Prediction error of every transition ``[*]``: |r̂ - r| + state_weight · mean |ŝ' - s'| (Meta-DT: |r̂ - r|)."""
    out = world(batch)
    err = (out["reward"] - batch["rewards"]).abs()
    if state_weight:
        err = err + state_weight * (out["next_state"] - batch["next_states"]).abs().mean(-1)
    return err


def segment_scores(errors: np.ndarray, length: int, horizon: int) -> tuple[np.ndarray, int]:
    """Summed error of every ``length``-step window of one episode, and the first window's start.

    Windows start at ``h .. T - length`` (Meta-DT skips the first h steps, whose representation saw
    zero padding); an episode too short for that starts them at ``max(0, T - length)`` instead.
    """
    T = len(errors)
    last = max(T - length, 0)
    first = min(int(horizon), last)
    csum = np.concatenate([[0.0], np.cumsum(errors, dtype=np.float64)])
    starts = np.arange(first, last + 1)
    return csum[np.minimum(starts + length, T)] - csum[starts], first


def select_start(errors: np.ndarray, length: int, horizon: int, mode: str = "max",
                 rng: np.random.Generator | None = None) -> int:
    """Start of the complementary segment: the highest-error window (``max``) or one drawn ∝ error."""
    scores, first = segment_scores(errors, length, horizon)
    if mode == "max":
        return first + int(np.argmax(scores))
    if mode != "proportional":
        raise ValueError(f"segment selection must be 'max' or 'proportional', got {mode!r}")
    total = scores.sum()
    p = scores / total if total > 0 else np.full(len(scores), 1.0 / len(scores))
    return first + int((rng or np.random.default_rng()).choice(len(scores), p=p))


class MetaDT(PromptDT):
    """Prompt-DT with Meta-DT's task representation fused into every trajectory state token."""

    TOKEN_ORDER = "Rsa"

    def __init__(self, cfg: ModelConfig, obs_dim: int, act_dim: int, max_timestep: int, n_train_tasks: int,
                 action_high: torch.Tensor | None = None, action_low: torch.Tensor | None = None) -> None:
        super().__init__(cfg, obs_dim, act_dim, max_timestep, n_train_tasks, action_high, action_low)
        m = cfg.metadt
        E = self.embed_dim
        self.state_proj = nn.Linear(obs_dim, m.context_dim)  # Meta-DT's state_encoder (s -> context_dim)
        # the trajectory's state token embeds cat(W s, z) [2 * context_dim]
        self.traj_embed = StepEmbedding(2 * m.context_dim, act_dim, E, max_timestep, self.TOKEN_ORDER,
                                        layer_norm=True)
        self.world = WorldModel(obs_dim, act_dim, m)
        self.world.requires_grad_(False)  # trained in its own stage (worldmodel.py), frozen for the policy
        self.use_prompt = m.prompt == "complementary"

    def contexts(self, batch: dict[str, torch.Tensor]) -> torch.Tensor:
        """z_t of every trajectory step ``[B, K, context_dim]`` (``batch["contexts"]`` when given)."""
        if "contexts" in batch:
            return batch["contexts"]
        with torch.no_grad():  # the world model is frozen while the policy trains
            return self.world.encode(batch)

    def trajectory_tokens(self, batch: dict[str, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
        """The state token carries z_t: ``[state_proj(s_t), z_t]`` -> ``[B, 3K, E]`` (the rest is PromptDT.forward)."""
        z = self.contexts(batch).to(batch["states"].dtype)  # [B, K, c]
        s = torch.cat([self.state_proj(batch["states"]), z], dim=-1)  # [B, K, 2c]
        return self.traj_embed(s, batch["actions"], batch["rtg"], batch["timesteps"], batch["mask"])

    def has_prompt(self, batch: dict[str, torch.Tensor]) -> bool:
        """Meta-DT trains its first steps prompt-free: prompt tokens only when the batch has them."""
        return "prompt_states" in batch
