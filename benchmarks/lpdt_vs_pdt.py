"""LPDT (SmolLM2-135M + LoRA) vs its two random-init controls vs Prompt-DT.

    .venv/bin/python benchmarks/lpdt_vs_pdt.py --out bench_out [--steps 300] [--layers 1] [--seeds 0 1 2]

On Point-robot, at data ratios 1.0 and 0.1, each method trains with the same budget (steps,
batch, lr, warm-up) and is evaluated on the 5 unseen tasks (20 episodes × 3 eval seeds).
Runs are resumable: a run whose evaluation exists is skipped. The table is printed and written
to OUT/results.md (copy it into docs/results.md with the command line and machine).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))
os.environ.setdefault("HF_HUB_OFFLINE", "1")

from lpdt.collect.pipeline import collect  # noqa: E402
from lpdt.config import make_config  # noqa: E402
from lpdt.eval.evaluate import evaluate_run  # noqa: E402
from lpdt.methods import method_overrides  # noqa: E402
from lpdt.report.build import build_report  # noqa: E402
from lpdt.report.tables import cells_table, markdown  # noqa: E402
from lpdt.runs import run_name  # noqa: E402
from lpdt.train.loop import train


def methods(layers: int, reg: str) -> dict[str, list[str]]:
    """Prompt-DT, LPDT, and both pre-training controls (``lpdt.methods``): random weights fully
    fine-tuned (the fair control) and LoRA on frozen random weights (the named second control)."""
    lm = ["model.backbone.lm=smollm2-135m", f"model.backbone.n_layers_keep={layers}"]
    return {
        "prompt-dt": method_overrides("prompt-dt"),
        f"lpdt-smollm2-{layers}L": method_overrides("lpdt") + lm + [f"model.reg={reg}"],
        f"random-init-full-smollm2-{layers}L": method_overrides("random-init") + lm + [f"model.reg={reg}"],
        f"random-init-lora-smollm2-{layers}L": method_overrides("random-init-lora") + lm + [f"model.reg={reg}"],
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default="bench_out")
    ap.add_argument("--data", default=None, help="data dir to reuse (default OUT/data; collected if missing)")
    ap.add_argument("--steps", type=int, default=400)
    ap.add_argument("--batch-per-task", type=int, default=1)
    ap.add_argument("--lr", type=float, default=1e-3)
    ap.add_argument("--layers", type=int, default=1, help="SmolLM2 layers kept")
    ap.add_argument("--reg", default="classifier")
    ap.add_argument("--ratios", type=float, nargs="+", default=[1.0, 0.1])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--methods", nargs="*", help="subset of method names")
    a = ap.parse_args()
    out = Path(a.out)
    common = [f"data_dir={a.data or out / 'data'}", f"runs_dir={out}/runs", f"train.steps={a.steps}",
              f"train.batch_per_task={a.batch_per_task}", f"train.lr={a.lr}", f"train.warmup_steps={a.steps // 10}",
              f"train.ckpt_every={a.steps}", "train.log_every=25",
              "collect.backend=ensemble", "collect.sac_steps=2000"]
    collect(make_config(overrides=common))
    timings = {}
    run_dirs = []
    for name, ov in methods(a.layers, a.reg).items():
        if a.methods and name not in a.methods:
            continue
        for ratio in a.ratios:
            for seed in a.seeds:
                cfg = make_config(overrides=common + ov + [f"train.ratio={ratio}", f"train.seed={seed}",
                                                          f"name={name}_r{ratio}_s{seed}"])
                run = Path(cfg.runs_dir) / run_name(cfg)
                ev = run / "eval" / "last.json"
                if not ev.is_file():
                    t = time.perf_counter()
                    if not (run / "checkpoints" / "last.json").is_file():
                        train(cfg)
                    t_train = time.perf_counter() - t
                    evaluate_run(run, cfg.eval)
                    timings[run.name] = {"train_s": t_train, "total_s": time.perf_counter() - t}
                run_dirs.append(run)
    table = markdown([cells_table(build_report(run_dirs, aggregates=False).cells)])
    print(table)
    (out / "results.md").write_text(
        f"budget: {a.steps} steps, batch {a.batch_per_task}/task, lr {a.lr}, reg {a.reg}, SmolLM2 layers {a.layers}\n\n"
        + table + "\n\n" + json.dumps(timings, indent=1) + "\n")


if __name__ == "__main__":
    main()
