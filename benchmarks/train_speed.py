"""Training-step throughput against the bare backbone, side by side in one run.

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/train_speed.py [--models pdt,lpdt-gpt2]
        [--device cpu|cuda] [--steps 20] [--batch-per-task 8] [--lpdt-layers 12] [--amp auto]
        [--compile] [--peak-tflops 989] [--json out.json]
    .venv/bin/python benchmarks/train_speed.py --device cpu --steps 2 --tasks 3 --lpdt-layers 1   # smoke

At the paper's batch (``--batch-per-task 8`` × 45 training tasks = 360 sequences, K* = 5, K = 20,
i.e. 75 tokens a sequence) and for each model:

- ``pdt``: Prompt-DT, scratch GPT-2 (3 layers, 1 head, 128 wide), every weight trains;
- ``lpdt-gpt2``: LPDT on a GPT-2-124M-shaped backbone (12 layers, 12 heads, 768 wide; random
  weights from its config — no hub needed; ``--lpdt-layers`` keeps the first N for CPUs), LoRA
  r 16 on q, k, v.

It times (1) the real training step — ``lpdt.train.loop.train_step`` on a fresh sampler batch,
with the sampler, the host→device copy and the lr schedule — and (2) the bare backbone's forward +
backward on a token tensor of the same shape ``[B, 75, E]`` (requires grad, as the real input
does, under the same autocast). Their ratio is the step's overhead over the model itself; a
third, synchronised pass splits the step into sample / to-device / forward / loss / backward /
clip / optimiser, to say where the rest goes. Reported: steps/s, tokens/s and (``--device cuda``)
model FLOP utilisation against ``--peak-tflops`` (H100 SXM dense bf16: 989). Model FLOPs per
step: forward 2·N·T for the N matmul weights plus 4·L·S²·d per sequence for attention; backward
twice the forward for trainable weights and attention, once for frozen (LoRA) weights (input
gradients only).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
os.environ.setdefault("HF_HUB_OFFLINE", "1")

from tests.conftest import make_episodes  # noqa: E402

from lpdt.config import make_config  # noqa: E402
from lpdt.methods.dt.prompt_dt import PromptDT  # noqa: E402
from lpdt.methods.dt.sampler import PromptBatchSampler  # noqa: E402
from lpdt.train import loop  # noqa: E402

N_TASKS = 45


def gpt2_124m_dir(root: Path) -> Path:
    """A folder holding only GPT-2-124M's config.json (the backbone is built from it with random weights)."""
    from transformers import GPT2Config

    path = root / "gpt2-124m-config"
    GPT2Config(n_embd=768, n_layer=12, n_head=12, n_positions=1024).save_pretrained(path)
    return path


def model_overrides(name: str, lm_dir: Path, layers: int) -> list[str]:
    if name == "pdt":
        return ["model.backbone.kind=scratch"]
    if name == "lpdt-gpt2":
        return ["model.backbone.kind=pretrained", f"model.backbone.lm={lm_dir}", "model.backbone.init=random",
                "model.backbone.finetune=lora", f"model.backbone.n_layers_keep={layers}"]
    raise SystemExit(f"unknown model {name!r}: pdt or lpdt-gpt2")


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize()


def _matmul_params(model: torch.nn.Module) -> tuple[int, int]:
    """(trainable, frozen) numbers of matmul weights: Linear / Conv1D weights and LoRA factors."""
    train = frozen = 0
    for mod in model.modules():
        for pname, p in mod.named_parameters(recurse=False):
            is_mm = (pname == "weight" and p.ndim == 2 and not isinstance(mod, torch.nn.Embedding)) or "lora_" in pname
            if is_mm:
                if p.requires_grad:
                    train += p.numel()
                else:
                    frozen += p.numel()
    return train, frozen


def step_flops(model: PromptDT, batch: int, seq: int) -> float:
    """Model FLOPs of one training step (see the module docstring)."""
    train, frozen = _matmul_params(model)
    cfg = model.backbone.model.config
    layers, d = int(cfg.num_hidden_layers), int(cfg.hidden_size)
    tokens = batch * seq
    attn_fwd = 4.0 * layers * seq * seq * d * batch
    fwd = 2.0 * (train + frozen) * tokens + attn_fwd
    bwd = 2.0 * (2.0 * train * tokens) + 2.0 * frozen * tokens + 2.0 * attn_fwd
    return fwd + bwd


def timed_loop(fn, steps: int, device: torch.device) -> float:
    """Seconds per call of ``fn`` over ``steps`` calls after 2 warm-up calls (one sync at each end)."""
    for _ in range(2):
        fn()
    _sync(device)
    tic = time.perf_counter()
    for _ in range(steps):
        fn()
    _sync(device)
    return (time.perf_counter() - tic) / steps


def bench_model(name: str, args: argparse.Namespace, device: torch.device, lm_dir: Path) -> dict:
    cfg = make_config(overrides=model_overrides(name, lm_dir, args.lpdt_layers) + [
        f"train.batch_per_task={args.batch_per_task}", f"train.amp={args.amp}", "model.reg=classifier",
        f"train.compile={str(args.compile).lower()}", f"device={device.type}"])
    tasks = list(range(args.tasks))
    eps = make_episodes(tasks, n_eps=20, T=20, obs_dim=2, act_dim=2)
    sampler = PromptBatchSampler(eps, eps, tasks, context_len=cfg.model.context_len,
                                 prompt_len=cfg.model.prompt_len, batch_per_task=args.batch_per_task, rtg_scale=10.0)
    torch.manual_seed(0)
    model = PromptDT(cfg.model, 2, 2, 20, len(tasks), action_high=torch.tensor([0.1, 0.1])).to(device).train()
    opt = loop.make_optimizer(model, cfg)
    sched = loop.warmup_schedule(opt, cfg.train.warmup_steps)
    fwd = torch.compile(model) if args.compile else model
    trainable = [p for p in model.parameters() if p.requires_grad]
    B = sampler.batch_size
    seq = 3 * (cfg.model.prompt_len + cfg.model.context_len)

    def step() -> None:  # what the training loop does per step
        batch = sampler.sample_torch(device)
        loop.train_step(cfg, fwd, batch, opt, trainable, device)
        sched.step()

    x = torch.randn(B, seq, model.embed_dim, device=device, requires_grad=True)
    mask = torch.ones(B, seq, dtype=torch.long, device=device)
    bare_bb = torch.compile(model.backbone) if args.compile else model.backbone

    def bare() -> None:  # the backbone alone, same token tensor, same autocast
        ctx = loop._autocast(cfg, device)
        with ctx if ctx is not None else contextlib.nullcontext():
            h = bare_bb(x, mask)
        model.zero_grad(set_to_none=True)
        h.float().pow(2).mean().backward()

    step_s, bare_s = [], []
    for _ in range(args.repeats):  # interleaved, so machine load hits both alike
        step_s.append(timed_loop(step, args.steps, device))
        bare_s.append(timed_loop(bare, args.steps, device))
    step_t, bare_t = min(step_s), min(bare_s)
    parts = breakdown(cfg, model, fwd, sampler, opt, trainable, device, max(1, min(args.steps, 5)))
    flops = step_flops(model, B, seq)
    rec = {
        "model": name, "device": str(device), "batch": B, "seq_tokens": seq, "amp": cfg.train.amp,
        "compile": args.compile, "params": loop.param_counts(model),
        "step_s": step_t, "bare_fwd_bwd_s": bare_t, "step_over_bare": step_t / bare_t,
        "steps_per_s": 1.0 / step_t, "tokens_per_s": B * seq / step_t,
        "model_tflop_per_step": flops / 1e12, "achieved_tflops": flops / step_t / 1e12,
        "breakdown_s": parts,
    }
    if device.type == "cuda":
        rec["mfu"] = flops / step_t / (args.peak_tflops * 1e12)
        rec["peak_tflops"] = args.peak_tflops
        rec["gpu"] = torch.cuda.get_device_name(device)
    return rec


def breakdown(cfg, model, fwd, sampler, opt, trainable, device, n: int) -> dict[str, float]:
    """Mean seconds per part of a step, each part synchronised (slower than the real step on a GPU)."""
    from lpdt.methods.dt.losses import total_loss

    acc: dict[str, float] = {}

    def tick(key: str, tic: float) -> float:
        _sync(device)
        now = time.perf_counter()
        acc[key] = acc.get(key, 0.0) + (now - tic) / n
        return now

    for _ in range(n):
        _sync(device)
        t = time.perf_counter()
        arrays = sampler.sample()
        t = tick("sample", t)
        batch = {k: torch.from_numpy(np.ascontiguousarray(v)).to(device) for k, v in arrays.items()}
        t = tick("to_device", t)
        ctx = loop._autocast(cfg, device)
        with ctx if ctx is not None else contextlib.nullcontext():
            out = fwd(batch)
        t = tick("forward", t)
        out = {k: v.float() for k, v in out.items()}
        loss, _ = total_loss(out, batch, cfg.model, as_tensors=True)
        t = tick("loss", t)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        t = tick("backward", t)
        torch.nn.utils.clip_grad_norm_(trainable, cfg.train.grad_clip)
        t = tick("clip", t)
        opt.step()
        tick("optimizer", t)
    return acc


def table(rows: list[dict]) -> str:
    lines = ["| model, batch × tokens | device | step | bare fwd+bwd | step / bare | steps/s | tokens/s | TFLOP/s "
             "| MFU |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        mfu = f"{100 * r['mfu']:.1f} %" if "mfu" in r else "—"
        lines.append(f"| {r['model']}, {r['batch']} × {r['seq_tokens']} | {r['device']} | {1e3 * r['step_s']:.1f} ms "
                     f"| {1e3 * r['bare_fwd_bwd_s']:.1f} ms | {r['step_over_bare']:.2f} | {r['steps_per_s']:.2f} "
                     f"| {r['tokens_per_s']:,.0f} | {r['achieved_tflops']:.3f} | {mfu} |")
    lines.append("")
    for r in rows:
        total = sum(r["breakdown_s"].values())
        lines.append(f"{r['model']} (synchronised parts, {1e3 * total:.1f} ms): " + ", ".join(
            f"{k} {1e3 * v:.1f} ms ({100 * v / total:.0f} %)" for k, v in r["breakdown_s"].items()))
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--models", default="pdt,lpdt-gpt2", help="comma-separated: pdt, lpdt-gpt2")
    ap.add_argument("--device", default="cpu", help="cpu or cuda")
    ap.add_argument("--steps", type=int, default=20, help="timed steps per measurement (after 2 warm-up steps)")
    ap.add_argument("--repeats", type=int, default=2, help="interleaved step/bare measurements (best kept)")
    ap.add_argument("--batch-per-task", type=int, default=8, help="sequences per training task")
    ap.add_argument("--tasks", type=int, default=N_TASKS, help="training tasks (45: the paper's batch is 8 x 45)")
    ap.add_argument("--lpdt-layers", type=int, default=12, help="GPT-2-124M layers kept (12 = all)")
    ap.add_argument("--amp", default="auto", choices=["auto", "bf16", "none"], help="train.amp")
    ap.add_argument("--compile", action="store_true", help="torch.compile the model (train.compile=true)")
    ap.add_argument("--peak-tflops", type=float, default=989.0, help="the card's dense bf16 peak, for MFU")
    ap.add_argument("--json", default="", help="also write the results here")
    a = ap.parse_args()
    device = torch.device(a.device)
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, device {device}"
          + (f" ({torch.cuda.get_device_name(device)})" if device.type == "cuda" else ""))
    with tempfile.TemporaryDirectory() as tmp:
        lm_dir = gpt2_124m_dir(Path(tmp))
        rows = [bench_model(m, a, device, lm_dir) for m in a.models.split(",") if m]
    print(table(rows))
    if a.json:
        Path(a.json).write_text(json.dumps(rows, indent=2))


if __name__ == "__main__":
    main()
