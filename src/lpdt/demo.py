"""``lpdt demo``: the whole pipeline on Point-robot, offline, in minutes on a CPU.

1. collect: SAC on all 50 tasks (batched ensemble), expert/medium/mixed datasets + prompts;
2. train: Prompt-DT (scratch GPT-2, 3 layers, 1 head, 128 wide) and LPDT (SmolLM2-135M, a
   real pre-trained LM shipped offline, first layer, LoRA on q/k/v, classifier prompt
   regularisation) on the 45 training tasks, same data, steps, batch and learning rate;
3. eval: the 5 unseen tasks × 20 episodes × 3 seeds, one prompt per task and seed;
4. print both beside a random policy and the behaviour data's own return on those tasks.

The budgets are far smaller than the paper's, and the demo says so on screen: it shows the
toolkit working end to end, it does not test the paper's claim that LPDT beats Prompt-DT.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

from lpdt.config import Config, make_config

DEMO_BASE: dict[str, Any] = {
    "family": "point_robot",
    "name": "demo_prompt-dt",
    "collect": {"backend": "ensemble", "sac_steps": 2000, "checkpoint_every": 200, "episodes": 100,
                "prompt_episodes": 5, "workers": 2},
    "model": {"reg": "none", "backbone": {"kind": "scratch"}},
    "train": {"quality": "expert", "steps": 300, "batch_per_task": 2, "warmup_steps": 30, "lr": 1e-3,
              "log_every": 50, "ckpt_every": 300},
    "eval": {"episodes": 20, "seeds": [0, 1, 2]},
}
PAPER_TRAIN_STEPS = 50_000
DEMO_LPDT: list[str] = [
    "name=demo_lpdt", "model.backbone.kind=pretrained", "model.backbone.lm=smollm2-135m",
    "model.backbone.n_layers_keep=1", "model.backbone.init=pretrained", "model.backbone.finetune=lora",
    "model.reg=classifier",
]
"""LPDT's settings in the demo (after the user's overrides): SmolLM2-135M's first layer, LoRA, classifier."""


def demo_config(out: str | Path, preset: str | None = None, overrides: list[str] | None = None) -> Config:
    """The demo's config: :data:`DEMO_BASE`, then a preset and overrides; data and runs under ``out``."""
    out = Path(out)
    base = {**DEMO_BASE, "data_dir": str(out / "data"), "runs_dir": str(out / "runs")}
    return make_config(preset, overrides, base=base)


def run_demo(
    out: str | Path = "demo_out", preset: str | None = None, overrides: list[str] | None = None,
    with_lpdt: bool = True,
) -> dict:
    """Run the demo; returns the table's numbers (``prompt_dt``, ``lpdt``, ``random``, ``behaviour``)."""
    from lpdt.collect.pipeline import collect
    from lpdt.envs import family_from_config
    from lpdt.eval.evaluate import behaviour_reference, evaluate_run, random_reference
    from lpdt.runs import run_name
    from lpdt.train.loop import train
    from lpdt.utils import atomic_write_json

    cfg = demo_config(out, preset, overrides)
    fam = family_from_config(cfg)
    t0 = time.perf_counter()
    sac = cfg.collect.sac_steps or fam.sac_steps
    print(f"lpdt demo — {fam.name}: collect → train → evaluate on unseen tasks {fam.test_tasks}")
    print(f"  budgets: SAC {sac} steps/task (paper: {fam.sac_steps}); training {cfg.train.steps} steps "
          f"(paper: ~{PAPER_TRAIN_STEPS}) of batch {cfg.train.batch_per_task}/task (paper: 8), "
          f"warm-up {cfg.train.warmup_steps}, lr {cfg.train.lr}"
          + ("  [smaller than the paper's, to finish in minutes on a CPU]"
             if cfg.train.steps < PAPER_TRAIN_STEPS else ""))

    print("\n[1/3] collecting behaviour data")
    collect(cfg)
    t1 = time.perf_counter()

    runs: dict[str, Path] = {}
    names = {"prompt_dt": "Prompt-DT", "lpdt": "LPDT (SmolLM2-135M 4-bit, 1 layer, LoRA, classifier)"}
    configs = {"prompt_dt": cfg}
    if with_lpdt:
        configs["lpdt"] = demo_config(out, preset, list(overrides or []) + DEMO_LPDT)
    for i, (key, c) in enumerate(configs.items()):
        print(f"\n[2/3] training {names[key]} ({i + 1}/{len(configs)})")
        run_dir = Path(c.runs_dir) / run_name(c)
        if (run_dir / "checkpoints" / "last.json").is_file():
            import shutil

            shutil.rmtree(run_dir)  # the demo always trains afresh
        train(c)
        runs[key] = run_dir
    t2 = time.perf_counter()

    print("\n[3/3] evaluating on the unseen tasks")
    res = {key: evaluate_run(run_dir, cfg.eval) for key, run_dir in runs.items()}
    rnd = random_reference(fam, cfg.eval.episodes, cfg.eval.seeds)
    beh = behaviour_reference(cfg.data_dir, fam, cfg.train.quality)
    t3 = time.perf_counter()

    rows = [(f"{names[k]} (trained here)", f"{r['mean']:.2f} ± {r['std']:.2f}", f"{len(cfg.eval.seeds)} eval seeds")
            for k, r in res.items()]
    rows += [
        ("Random policy", f"{rnd['mean']:.2f} ± {rnd['std']:.2f}", f"{len(cfg.eval.seeds)} seeds"),
        (f"Behaviour data ({cfg.train.quality}, same tasks)", f"{beh['mean']:.2f} ± {beh['std']:.2f}",
         "std over tasks"),
    ]
    print(f"\nReturn on the {len(fam.test_tasks)} unseen {fam.name} tasks {fam.test_tasks} "
          f"({cfg.eval.episodes} episodes each; higher is better):\n")
    print("| method | return | ± over |\n|---|---|---|")
    for r in rows:
        print(f"| {r[0]} | {r[1]} | {r[2]} |")
    print(f"\nOne training seed and {cfg.train.steps} steps (the paper: 3 seeds, ~{PAPER_TRAIN_STEPS:,} steps, "
          "GPT-2 with all 12 layers): this shows the pipeline working, it does not test the paper's claim that "
          "LPDT beats Prompt-DT. For that, see configs/sweeps/ and docs/results.md.")
    print(f"\nwall time: collect {t1 - t0:.0f} s, train {t2 - t1:.0f} s, eval {t3 - t2:.0f} s, "
          f"total {t3 - t0:.0f} s. Results: {', '.join(str(r) + '/eval/' for r in runs.values())}")
    summary = {**res, "random": rnd, "behaviour": beh,
               "wall_s": {"collect": t1 - t0, "train": t2 - t1, "eval": t3 - t2, "total": t3 - t0}}
    atomic_write_json(Path(cfg.runs_dir) / "demo_summary.json", summary)
    return summary
