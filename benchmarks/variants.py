"""The variants benchmark: a short CPU-scale run of every sequence-model variant on Point-robot.

    .venv/bin/python benchmarks/variants.py --data demo_out/data --out variants_out [--steps 500]

Trains Prompt-DT, Prompt-Rein, Prompt-EDT, Prompt-DT-Text-Embedding (frozen SmolLM2, 1 layer)
with one budget, evaluates each on the 5 unseen tasks (20 episodes × 3 seeds), also evaluates
Prompt-Rein with DT-style fixed targets and Prompt-DT with prompt selection, and prints the
table with wall times. Resumable: finished evaluations are skipped.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from dataclasses import replace
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))
os.environ.setdefault("HF_HUB_OFFLINE", "1")

from lpdt.config import make_config  # noqa: E402
from lpdt.eval.evaluate import evaluate_run  # noqa: E402
from lpdt.train.loop import train  # noqa: E402

VARIANTS = {
    "prompt-dt": [],
    "prompt-rein": ["model.variant=reinformer"],
    "prompt-edt": ["model.variant=edt"],
    "prompt-dt-textemb": ["model.prompt_embed=text", "model.text_lm=smollm2-135m", "model.text_lm_layers=1"],
}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", default="demo_out/data")
    ap.add_argument("--out", default="variants_out")
    ap.add_argument("--steps", type=int, default=500)
    ap.add_argument("--batch-per-task", type=int, default=2)
    a = ap.parse_args()
    common = [f"data_dir={a.data}", f"runs_dir={a.out}/runs", f"train.steps={a.steps}",
              f"train.batch_per_task={a.batch_per_task}", "train.lr=1e-3", f"train.warmup_steps={a.steps // 10}",
              f"train.ckpt_every={a.steps}", "train.log_every=50"]
    rows = []
    for name, ov in VARIANTS.items():
        cfg = make_config(overrides=common + ov + [f"name={name}"])
        run = Path(cfg.runs_dir) / name
        evals = [("", cfg.eval)]
        if name == "prompt-rein":
            evals.append((" (fixed target)", replace(cfg.eval, rein_inference="target")))
        if name == "prompt-dt":
            evals.append((" + prompt selection", replace(cfg.eval, prompt="select")))
        t0 = time.perf_counter()
        if not (run / "checkpoints" / "last.json").is_file():
            train(cfg)
        t_train = time.perf_counter() - t0
        for label, ecfg in evals:
            t1 = time.perf_counter()
            res = evaluate_run(run, ecfg, save=False)
            rows.append({"method": name + label, "mean": res["mean"], "std": res["std"],
                         "train_s": t_train, "eval_s": time.perf_counter() - t1,
                         "online_episodes": res.get("online_episodes_used", 0)})
            print(json.dumps(rows[-1]))
    lines = ["| method | return (mean ± std, 3 eval seeds) | train s | eval s | online episodes for selection |",
             "|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['method']} | {r['mean']:.2f} ± {r['std']:.2f} | {r['train_s']:.0f} | {r['eval_s']:.0f} "
                     f"| {r['online_episodes']} |")
    table = "\n".join(lines)
    print(table)
    Path(a.out).mkdir(parents=True, exist_ok=True)
    (Path(a.out) / "results.md").write_text(f"budget: {a.steps} steps, batch {a.batch_per_task}/task\n\n{table}\n")


if __name__ == "__main__":
    main()
