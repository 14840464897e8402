"""Prompt Decision Transformer / LPDT (paper §2.2, §3; docs/design.md, §2).

Input per sample: a prompt of K* steps of the same task, then the last K steps
of the trajectory. Tokens are (R, s, a) per step; prompt and trajectory have
their own linear embeddings and their own learned timestep embeddings. The
token sequence ``[prompt tokens | trajectory tokens]`` goes through the
backbone (scratch GPT-2 = Prompt-DT, pre-trained LM = LPDT) via
``inputs_embeds``; the action of step t is read at step t's *state* token, so
it sees R_t and s_t but never a_t, and is squashed into the action box
``[low, high]`` by ``low + (tanh(x) + 1) / 2 · (high − low)``.

Embedding order, as in the paper's code (panxulab/LPDT) for Prompt-DT and LPDT
alike, so the two differ only in the backbone's initialisation:

- trajectory tokens: ``LayerNorm(stack(E_R R, E_s s, E_a a)) + E_t(t)`` (LPDT normalises
  before adding the timestep embedding; Prompt-DT's own code adds it before);
- prompt tokens: ``stack(...) + E*_t(t)``, no LayerNorm (both reference codes);
- one embedding dropout: GPT-2's own ``embd_pdrop`` inside the backbone; a backbone
  without one (Llama, Qwen) gets ``model.embed_dropout`` here instead.

With ``model.prompt_embed=text`` the prompt embedding is a frozen pre-trained LM's
(``text_embed.py``, paper Table 4); Reinformer and EDT live in
``reinformer.py`` and ``edt.py``.

The whole method, in reading order:

- sampler inputs: ``data/sampler.py`` — ``PromptBatchSampler.sample`` (prompt + K-step
  windows per training task, left-padded), ``model_inputs`` (state normalisation,
  return-to-go scaling, shared with evaluation);
- model: this file — :class:`StepEmbedding`, :meth:`PromptDT.forward`, :meth:`PromptDT.heads`;
  backbones in ``models/backbones.py`` (LoRA in ``models/lora.py``), regulariser g in
  ``regularizers.py``;
- loss: ``train/losses.py`` — ``total_loss`` = masked action MSE + λ·(classifier | InfoNCE);
- acting: ``eval/fast.py`` — ``FastDTPolicy.act``, the default (``eval.fast=true``): the prompt's
  keys/values cached once per episode, then incremental decoding, exactly the plain path's actions);
  the plain path it is tested against is ``policy.py``'s ``DTPolicy.act`` (one full batched
  forward per env step); both update the return-to-go in ``DTPolicy.observe`` (R_{t+1} = R_t − r_t / scale).
"""

from __future__ import annotations

import torch
from torch import nn

from lpdt.config import ModelConfig
from lpdt.methods.dt.regularizers import PromptEncoder
from lpdt.methods.dt.text_embed import TextPromptEmbedding, text_lm_config
from lpdt.models.backbones import build_backbone


class StepEmbedding(nn.Module):
    """Embeds steps into interleaved tokens ``[B, 3L, E]`` plus their mask.

    ``order`` is the token order within a step: ``Rsa`` (DT) or ``sRa`` (Reinformer, EDT).
    ``layer_norm``: normalise the stacked tokens before the timestep embedding is added
    (the trajectory, as in LPDT's code); the prompt has none.
    """

    def __init__(
        self, obs_dim: int, act_dim: int, embed_dim: int, max_timestep: int, order: str = "Rsa",
        layer_norm: bool = False,
    ) -> None:
        super().__init__()
        if sorted(order) != sorted("Rsa"):
            raise ValueError(f"token order {order!r} must be a permutation of 'Rsa'")
        self.order = order
        self.ret = nn.Linear(1, embed_dim)
        self.state = nn.Linear(obs_dim, embed_dim)
        self.action = nn.Linear(act_dim, embed_dim)
        self.timestep = nn.Embedding(max_timestep, embed_dim)
        self.norm = nn.LayerNorm(embed_dim) if layer_norm else nn.Identity()

    def forward(
        self, states: torch.Tensor, actions: torch.Tensor, rtg: torch.Tensor, timesteps: torch.Tensor,
        mask: torch.Tensor,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        B, L = states.shape[:2]
        tok = {"R": self.ret(rtg), "s": self.state(states), "a": self.action(actions)}  # each [B, L, E]
        tokens = self.norm(torch.stack([tok[c] for c in self.order], dim=2))  # [B, L, 3, E] in self.order
        t = self.timestep(timesteps).unsqueeze(2)  # [B, L, 1, E]: step t's time, broadcast over its 3 tokens
        tok_mask = mask.repeat_interleave(3, dim=1)  # [B, 3L]
        return (tokens + t).reshape(B, 3 * L, -1), tok_mask  # [B, 3L, E]


def prompt_embedding(
    cfg: ModelConfig, obs_dim: int, act_dim: int, embed_dim: int, max_timestep: int, order: str = "Rsa"
) -> nn.Module:
    """The prompt's embedding: learned linear embeddings, or (``prompt_embed=text``) a frozen LM's."""
    if cfg.prompt_embed == "text":
        lm = build_backbone(text_lm_config(cfg))
        steps = StepEmbedding(obs_dim, act_dim, lm.hidden_size, max_timestep, order)
        return TextPromptEmbedding(lm, steps, embed_dim)
    return StepEmbedding(obs_dim, act_dim, embed_dim, max_timestep, order)


def build_reg_head(
    cfg: ModelConfig, embed_dim: int, n_train_tasks: int
) -> tuple[PromptEncoder | None, nn.Linear | None]:
    """The regulariser's head g (``regularizers.py``): ``(prompt_encoder, classifier)``.

    ``reg_arch=reference`` (panxulab/LPDT): one ``Linear → ReLU → Linear`` whose output is the task logits
    (classifier, ``classifier`` None) or InfoNCE's embedding; ``deep``: a 2-layer encoder, plus a linear
    classifier on it. ``reg_hidden`` None = the backbone width. ``reg_head_trainable=false`` freezes it at
    its initialisation (LPDT's code), the loss then trains only the prompt embeddings through it.
    """
    if cfg.reg == "none":
        return None, None
    h = cfg.reg_hidden or embed_dim
    classifier = None
    if cfg.reg_arch == "reference":
        encoder = PromptEncoder(embed_dim, h, n_train_tasks if cfg.reg == "classifier" else h)
    else:
        encoder = PromptEncoder(embed_dim, h)
        if cfg.reg == "classifier":
            classifier = nn.Linear(h, n_train_tasks)
    if not cfg.reg_head_trainable:
        for m in (encoder, classifier):
            if m is not None:
                m.requires_grad_(False)
    return encoder, classifier


class PromptDT(nn.Module):
    """Prompt-DT with a pluggable backbone and an optional prompt regulariser.

    Variants (Reinformer, EDT) change only :attr:`TOKEN_ORDER` and the read-out :meth:`heads`.
    """

    TOKEN_ORDER = "Rsa"
    """Token order within a step: return, state, action."""

    def __init__(
        self, cfg: ModelConfig, obs_dim: int, act_dim: int, max_timestep: int,
        n_train_tasks: int, action_high: torch.Tensor | None = None, action_low: torch.Tensor | None = None,
    ) -> None:
        """``action_low``/``action_high`` ``[act]``: the action box (default [-1, 1]; low defaults to -high)."""
        super().__init__()
        self.cfg = cfg
        self.obs_dim, self.act_dim = obs_dim, act_dim
        self.backbone = build_backbone(cfg.backbone)
        E = self.backbone.hidden_size
        self.embed_dim = E
        self.traj_embed = StepEmbedding(obs_dim, act_dim, E, max_timestep, self.TOKEN_ORDER, layer_norm=True)
        self.prompt_embed = prompt_embedding(cfg, obs_dim, act_dim, E, max_timestep, self.TOKEN_ORDER)
        # one embedding dropout: GPT-2's own embd_pdrop, or this one for backbones without (Llama, Qwen)
        self.embed_drop = nn.Identity() if self.backbone.has_embed_dropout else nn.Dropout(cfg.embed_dropout)
        self.action_head = nn.Linear(E, act_dim)
        high = torch.ones(act_dim) if action_high is None else torch.as_tensor(action_high, dtype=torch.float32)
        low = -high if action_low is None else torch.as_tensor(action_low, dtype=torch.float32)
        if low.shape != high.shape or not bool((low < high).all()):
            raise ValueError(f"action bounds need low < high elementwise, got low {low.tolist()}, high {high.tolist()}")
        self.register_buffer("action_low", low.clone(), persistent=True)
        self.register_buffer("action_high", high.clone(), persistent=True)
        self.prompt_encoder, self.classifier = build_reg_head(cfg, E, n_train_tasks)

    # ------------------------------------------------------------------ parameters
    def lm_parameters(self) -> list[nn.Parameter]:
        """Trainable parameters of the language-model side (LoRA or the whole backbone)."""
        return [p for p in self.backbone.lm_parameters() if p.requires_grad]

    def new_parameters(self) -> list[nn.Parameter]:
        """Trainable parameters outside the backbone: embeddings, heads, regulariser."""
        lm = {id(p) for p in self.backbone.parameters()}
        return [p for p in self.parameters() if p.requires_grad and id(p) not in lm]

    # ------------------------------------------------------------------ forward
    def embed_prompt(
        self, batch: dict[str, torch.Tensor], prefix: str = "prompt_"
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Prompt tokens ``[B, 3K*, E]`` (embeddings + timestep, no layer norm) and mask ``[B, 3K*]``."""
        return self.prompt_embed(
            batch[f"{prefix}states"], batch[f"{prefix}actions"], batch[f"{prefix}rtg"],
            batch[f"{prefix}timesteps"], batch[f"{prefix}mask"],
        )

    def squash(self, x: torch.Tensor) -> torch.Tensor:
        """Unbounded head output ``[..., act]`` -> an action in ``[low, high]`` (tanh, rescaled)."""
        return self.action_low + (torch.tanh(x) + 1.0) * 0.5 * (self.action_high - self.action_low)

    def heads(self, h: torch.Tensor) -> dict[str, torch.Tensor]:
        """Read-outs from trajectory hidden states ``[B, K, 3, E]`` (tokens R, s, a)."""
        return {"action": self.squash(self.action_head(h[:, :, 1]))}  # [B, K, act] at the state token

    def forward(self, batch: dict[str, torch.Tensor], with_reg: bool = True) -> dict[str, torch.Tensor]:
        """Predictions per trajectory step (``action [B, K, act]``, ...) and the regulariser's outputs.

        Variants change the trajectory's tokens (:meth:`trajectory_tokens`) and whether a batch carries
        a prompt (:meth:`has_prompt`), not this sequence: [prompt tokens,] trajectory tokens -> backbone
        -> read-out at the trajectory's tokens -> :meth:`heads` (+ :meth:`reg_outputs` on the prompt).
        """
        t_tok, t_mask = self.trajectory_tokens(batch)  # [B, 3K, E], [B, 3K]
        prompt = self.has_prompt(batch)
        if prompt:
            p_tok, p_mask = self.embed_prompt(batch)  # [B, 3K*, E], [B, 3K*]
            x, attn = torch.cat([p_tok, t_tok], dim=1), torch.cat([p_mask, t_mask], dim=1)  # [B, 3(K*+K), E]
        else:
            x, attn = t_tok, t_mask  # [B, 3K, E]
        h = self.backbone(self.embed_drop(x), attn)  # [B, 3(K*+K), E]
        B, K = batch["states"].shape[:2]
        h = h[:, h.shape[1] - 3 * K:].reshape(B, K, 3, self.embed_dim)  # [B, K, 3, E] in TOKEN_ORDER
        out = self.heads(h)
        if with_reg and prompt:
            out.update(self.reg_outputs(batch, p_tok, p_mask))
        return out

    def trajectory_tokens(self, batch: dict[str, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
        """The trajectory's tokens ``[B, 3K, E]`` and mask ``[B, 3K]`` (Meta-DT adds z_t to the state)."""
        return self.traj_embed(batch["states"], batch["actions"], batch["rtg"], batch["timesteps"], batch["mask"])

    def has_prompt(self, batch: dict[str, torch.Tensor]) -> bool:
        """Whether the batch's sequences start with a prompt: always for Prompt-DT (a missing one is an error)."""
        return True

    def reg_outputs(
        self, batch: dict[str, torch.Tensor], p_tok: torch.Tensor, p_mask: torch.Tensor
    ) -> dict[str, torch.Tensor]:
        """The regulariser's outputs from the prompt tokens ``[B, 3K*, E]``: ``task_logits [B, n_tasks]``
        (classifier) or ``z``, ``z_pos [B, h]`` (InfoNCE, ``z_pos`` from the batch's second prompt)."""
        if self.prompt_encoder is None:
            return {}
        g = self.prompt_encoder(p_tok, p_mask)  # [B, out]
        if self.cfg.reg == "classifier":
            logits = g if self.classifier is None else self.classifier(g)  # reference: g's output is the logits
            return {"z": g, "task_logits": logits}  # [B, n_train_tasks]
        out = {"z": g}  # [B, h]
        if "prompt2_states" in batch:
            p2_tok, p2_mask = self.embed_prompt(batch, "prompt2_")
            out["z_pos"] = self.prompt_encoder(p2_tok, p2_mask)  # [B, h]
        return out
