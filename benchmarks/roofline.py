"""Training steps against this CPU's own matmul rate, side by side in one process.

    .venv/bin/python benchmarks/roofline.py [--models prompt-dt,lpdt-l2,lpdt-l8,meta-dt] [--threads 1,2] \
        [--amp none,bf16] [--steps 7] [--json results/roofline/roofline.json] [--smoke]

The models are the Cheetah study's round-two cells (``configs/sweeps/cheetah_cpu_r2.yaml``, Cheetah-dir, ratio
1.0, seed 0): Prompt-DT (scratch GPT-2, 3 x 128), LPDT-Classifier on SmolLM2-135M's first 2 layers (``lpdt-l2``)
and first 8 (``lpdt-l8``), LoRA r 64, and Meta-DT (3 x 128 plus its frozen world model); batch 8 x 2 tasks,
K 20, K* 5 (75 tokens a sequence). They train on synthetic episodes of Cheetah-dir's shapes (obs 20, act 6,
200 steps): a step's FLOPs and time depend on the shapes, not on the values, so no data need be collected.

For each model x torch threads x ``train.amp``:

- **FLOPs of one training step** (the learner's own update: forward, loss, backward, clip, AdamW), counted exactly
  by ``torch.utils.flop_counter.FlopCounterMode`` (matmuls, batched matmuls, attention; element-wise ops count
  0 there, so this is the matmul roofline);
- **the step's GEMMs**: every ``mm`` / ``addmm`` / ``bmm`` it dispatches, with its shape, recorded by a
  ``TorchDispatchMode``; the largest by FLOPs is the step's own matmul shape;
- **seconds per step** (median over ``--steps``, after 3 warm-up steps), and, interleaved with them (step,
  largest GEMM, square GEMM, step, ...) so that load drift hits all three alike, **torch's matmul rate** at the
  step's largest GEMM shape and at 2048 x 2048 x 2048, in the step's precision (bf16 under ``train.amp=bf16``);
- achieved GFLOP/s = FLOPs / seconds, and its share of each matmul rate.

``train.amp=bf16`` runs only where the CPU has ``avx512_bf16`` (read from /proc/cpuinfo; elsewhere bf16 is
emulated and ~20x slower than fp32). The JSON records the CPU (model name, family, model, flags that matter).
Nothing else should run beside it for the numbers to mean what they say.
"""

from __future__ import annotations

import argparse
import platform
import statistics
import sys
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402
import torch  # noqa: E402
from torch.utils._python_dispatch import TorchDispatchMode  # noqa: E402
from torch.utils.flop_counter import FlopCounterMode  # noqa: E402

from lpdt.config import make_config, to_dict  # noqa: E402
from lpdt.data.storage import Episode  # noqa: E402
from lpdt.registry import get_learner  # noqa: E402
from lpdt.sweep import load_sweep, select_cells  # noqa: E402
from lpdt.train import loop  # noqa: E402
from lpdt.utils import atomic_write_json, seed_everything  # noqa: E402

MODELS = {
    "prompt-dt": ("prompt-dt", []),
    "lpdt-l2": ("lpdt-classifier", []),
    "lpdt-l8": ("lpdt-classifier", ["model.backbone.n_layers_keep=8"]),
    "meta-dt": ("meta-dt", []),
}
"""Name -> (the study's method, extra overrides)."""

SQUARE = 2048


def cpu_info() -> dict[str, Any]:
    """The CPU as /proc/cpuinfo names it, and the flags that decide the matmul paths."""
    info: dict[str, Any] = {"machine": platform.machine(), "logical_cpus": torch.get_num_threads()}
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return info
    first = text.split("\n\n")[0]
    fields = dict(ln.split(":", 1) for ln in first.splitlines() if ":" in ln)
    fields = {k.strip(): v.strip() for k, v in fields.items()}
    flags = set(fields.get("flags", "").split())
    info.update(model_name=fields.get("model name"), cpu_family=fields.get("cpu family"), model=fields.get("model"),
                flags={f: f in flags for f in ("avx2", "avx512f", "avx512_bf16", "amx_bf16", "avx512_vnni")},
                logical_cpus=text.count("processor\t:"))
    return info


def synthetic_episodes(tasks: list[int], n_eps: int, T: int = 200, obs: int = 20, act: int = 6,
                       seed: int = 0) -> dict[int, list[Episode]]:
    rng = np.random.default_rng(seed)
    return {t: [Episode(rng.normal(size=(T, obs)).astype(np.float32),
                        rng.uniform(-1, 1, (T, act)).astype(np.float32), rng.normal(size=T).astype(np.float32), t)
                for _ in range(n_eps)] for t in tasks}


def use_synthetic_data() -> None:
    """The training loop's loaders return Cheetah-dir-shaped synthetic episodes (2 tasks)."""
    eps, prompts = synthetic_episodes([0, 1], 10), synthetic_episodes([0, 1], 5, seed=1)
    loop.load_episodes = lambda d, f, q, ts, r=1.0, **k: {int(t): eps[int(t)] for t in ts}
    loop.load_prompts = lambda d, f, ts: {int(t): prompts[int(t)] for t in ts}
    loop.check_task_params = lambda *a, **k: None


def cell_config(name: str, amp: str, smoke: bool) -> Any:
    method, extra = MODELS[name]
    only = f"sweep.only=family=cheetah_dir,train.ratio=1.0,train.seed=0,method={method}"
    (cell,) = select_cells(load_sweep(ROOT / "configs" / "sweeps" / "cheetah_cpu_r2.yaml", [only]))
    over = [*extra, f"train.amp={amp}", "device=cpu"]
    if smoke:
        over += ["train.batch_per_task=1", "model.backbone.n_layers_keep=1"] if "lpdt" in name else \
            ["train.batch_per_task=1"]
    return make_config(base=to_dict(cell.config), overrides=over)


def build(cfg: Any) -> tuple[Any, Any]:
    """The learner's sampler and update, as ``lpdt train`` makes them (Meta-DT: its sampler scored by the untrained
    world model, past its prompt-free warm-up, so every batch carries the prompt)."""
    learner = get_learner(cfg)
    cfg = learner.resolve(cfg)
    seed_everything(cfg.train.seed)
    sampler, info = loop.make_sampler(cfg)
    model = learner.build_model(cfg, info).train()
    if hasattr(sampler, "set_world"):
        model.world.requires_grad_(False).eval()
        sampler.set_world(model.world, "cpu")
        sampler.draws = cfg.model.metadt.no_prompt_steps
    opt = learner.make_optimizer(model, cfg)
    return sampler, learner.make_update(cfg, model, opt, torch.device("cpu"))


class GemmLog(TorchDispatchMode):
    """Every matrix multiply a step dispatches: ``(op, (M, K, N), batch, flops)``."""

    def __init__(self) -> None:
        super().__init__()
        self.gemms: list[tuple[str, tuple[int, int, int], int, int]] = []

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):  # noqa: ANN001, ANN204
        name = func.__name__.split(".")[0]
        if name in ("mm", "addmm", "bmm", "baddbmm"):
            a, b = (args[0], args[1]) if name in ("mm", "bmm") else (args[1], args[2])
            batch = a.shape[0] if a.ndim == 3 else 1
            m, k, n = a.shape[-2], a.shape[-1], b.shape[-1]
            self.gemms.append((name, (int(m), int(k), int(n)), int(batch), 2 * batch * m * k * n))
        return func(*args, **(kwargs or {}))


def matmul_seconds(m: int, k: int, n: int, dtype: torch.dtype, min_s: float = 0.05) -> float:
    """Seconds of one ``[m, k] @ [k, n]`` in ``dtype`` (repeated to at least ``min_s``; the mean)."""
    a, b = torch.randn(m, k, dtype=dtype), torch.randn(k, n, dtype=dtype)
    torch.mm(a, b)
    reps, tic = 0, time.perf_counter()
    while True:
        torch.mm(a, b)
        reps += 1
        el = time.perf_counter() - tic
        if el >= min_s and reps >= 3:
            return el / reps


def measure(name: str, threads: int, amp: str, steps: int, smoke: bool) -> dict[str, Any]:
    torch.set_num_threads(threads)
    cfg = cell_config(name, amp, smoke)
    sampler, update = build(cfg)
    batch = sampler.sample_torch("cpu")
    for _ in range(3):
        update(sampler.sample_torch("cpu"))
    with FlopCounterMode(display=False) as fc:
        update(batch)
    flops = int(fc.get_total_flops())
    log = GemmLog()
    with log:
        update(batch)
    gemm_flops = sum(g[3] for g in log.gemms)
    op, (m, k, n), nb, _ = max(log.gemms, key=lambda g: g[3])
    dtype = torch.bfloat16 if amp == "bf16" else torch.float32
    step_s, big_s, sq_s = [], [], []
    for _ in range(steps):
        b = sampler.sample_torch("cpu")
        tic = time.perf_counter()
        update(b)
        step_s.append(time.perf_counter() - tic)
        big_s.append(matmul_seconds(m, k, n, dtype))
        sq_s.append(matmul_seconds(SQUARE, SQUARE, SQUARE, dtype))
    s, big, sq = statistics.median(step_s), statistics.median(big_s), statistics.median(sq_s)
    achieved = flops / s / 1e9
    big_rate, sq_rate = 2 * m * k * n / big / 1e9, 2 * SQUARE**3 / sq / 1e9
    by_shape: dict[str, int] = {}
    for g in log.gemms:
        key = f"{g[0]} {g[2]}x[{g[1][0]}x{g[1][1]}]@[{g[1][1]}x{g[1][2]}]"
        by_shape[key] = by_shape.get(key, 0) + g[3]
    top = sorted(by_shape.items(), key=lambda kv: -kv[1])[:8]
    return {"model": name, "threads": threads, "amp": amp, "step_s": s, "step_s_all": step_s,
            "flops": flops, "gemm_flops_dispatched": gemm_flops, "gemms": len(log.gemms),
            "largest_gemm": {"op": op, "m": m, "k": k, "n": n, "batch": nb},
            "top_gemm_shapes": [{"shape": k_, "flops": v} for k_, v in top],
            "achieved_gflops": achieved, "matmul_gflops_step_shape": big_rate, "matmul_gflops_square": sq_rate,
            "share_of_step_shape": achieved / big_rate, "share_of_square": achieved / sq_rate,
            "batch": cfg.train.batch_per_task,
            "tokens_per_sequence": 3 * (cfg.model.context_len + cfg.model.prompt_len)}


def table(rows: list[dict[str, Any]]) -> str:
    out = ["| model | threads | amp | s/step | GFLOP/step | achieved GFLOP/s | matmul GFLOP/s (step's shape / 2048³) "
           "| share of matmul (step's shape / 2048³) | largest GEMM |",
           "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        g = r["largest_gemm"]
        out.append(f"| {r['model']} | {r['threads']} | {r['amp']} | {r['step_s']:.3f} | {r['flops'] / 1e9:.2f} | "
                   f"{r['achieved_gflops']:.1f} | {r['matmul_gflops_step_shape']:.1f} / {r['matmul_gflops_square']:.1f}"
                   f" | {r['share_of_step_shape']:.0%} / {r['share_of_square']:.0%} | "
                   f"{g['op']} [{g['m']}x{g['k']}]@[{g['k']}x{g['n']}] |")
    return "\n".join(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--models", default="prompt-dt,lpdt-l2,lpdt-l8,meta-dt")
    ap.add_argument("--threads", default="1,2")
    ap.add_argument("--amp", default="none,bf16", help="train.amp values; bf16 only where the CPU has avx512_bf16")
    ap.add_argument("--steps", type=int, default=7)
    ap.add_argument("--json", default="")
    ap.add_argument("--smoke", action="store_true", help="batch 1, one LM layer, 2 steps: that it runs")
    args = ap.parse_args()
    cpu = cpu_info()
    amps = [a for a in args.amp.split(",") if a != "bf16" or cpu.get("flags", {}).get("avx512_bf16")]
    if "bf16" in args.amp.split(",") and "bf16" not in amps:
        print("skipping train.amp=bf16: this CPU has no avx512_bf16 (bf16 would be emulated)", file=sys.stderr)
    use_synthetic_data()
    steps = 2 if args.smoke else args.steps
    rows = []
    for name in args.models.split(","):
        for threads in (int(t) for t in args.threads.split(",")):
            for amp in amps:
                r = measure(name, threads, amp, steps, args.smoke)
                rows.append(r)
                print(f"{name} threads={threads} amp={amp}: {r['step_s']:.3f} s/step, {r['flops'] / 1e9:.2f} GFLOP, "
                      f"{r['achieved_gflops']:.1f} GFLOP/s = {r['share_of_step_shape']:.0%} of the matmul rate at its "
                      f"largest GEMM ({r['matmul_gflops_step_shape']:.1f}), {r['share_of_square']:.0%} of 2048³'s "
                      f"({r['matmul_gflops_square']:.1f})", flush=True)
    print()
    print(table(rows))
    if args.json:
        atomic_write_json(Path(args.json), {"cpu": cpu, "torch": torch.__version__, "smoke": args.smoke,
                                            "command": " ".join(sys.argv), "rows": rows})


if __name__ == "__main__":
    main()
