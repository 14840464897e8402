"""Hand-made run folders (config.yaml, eval/last.json, metrics.jsonl, params.json) for report tests."""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import yaml

from lpdt.config import make_config, to_dict
from lpdt.train.loop import resolve_seeds

PDT: list[str] = []
LPDT_CLS = ["model.backbone.kind=pretrained", "model.backbone.init=pretrained", "model.backbone.finetune=lora",
            "model.reg=classifier"]


def make_run(
    runs: Path, name: str, per_task: Mapping[str, float] | Sequence[Mapping[str, float]], *overrides: str,
    seed: int = 0, references: Mapping[str, Mapping[str, float]] | None = None,
    metrics: Sequence[Mapping[str, Any]] | None = None, params: Mapping[str, Any] | None = None,
    family: str | None = None, rollout_s: Sequence[float] | None = None,
) -> Path:
    """A run folder whose eval file has ``per_task`` returns (one mapping per eval seed, or one for all)."""
    cfg = resolve_seeds(make_config(overrides=[*overrides, f"train.seed={seed}", f"name={name}",
                                               f"runs_dir={runs}"]))
    run = runs / name
    (run / "eval").mkdir(parents=True)
    (run / "config.yaml").write_text(yaml.safe_dump(to_dict(cfg), sort_keys=False))
    seeds = [per_task] if isinstance(per_task, Mapping) else list(per_task)
    entries = [{"seed": i, "score": sum(p.values()) / len(p), "per_task": dict(p)} for i, p in enumerate(seeds)]
    tasks = sorted(int(t) for t in seeds[0])
    ev: dict[str, Any] = {
        "run": name, "family": family or cfg.family, "tasks": tasks, "target": 0.0, "episodes": 2,
        "checkpoint": "last", "train_seed": seed, "quality": cfg.train.quality, "ratio": cfg.train.ratio,
        "variant": cfg.model.variant, "prompt": "random", "seeds": entries,
        "mean": sum(e["score"] for e in entries) / len(entries), "std": 0.0,
        "references": None if references is None else {k: dict(v) for k, v in references.items()},
    }
    if rollout_s is not None:
        ev["timing"] = {"rollout_s": list(rollout_s), "batch": len(tasks) * 2, "device": "cpu"}
    (run / "eval" / "last.json").write_text(json.dumps(ev))
    if metrics is not None:
        (run / "metrics.jsonl").write_text("".join(json.dumps(dict(m)) + "\n" for m in metrics))
    if params is not None:
        (run / "params.json").write_text(json.dumps(dict(params)))
    return run


def refs(random: Mapping[str, float], expert: Mapping[str, float]) -> dict[str, dict[str, float]]:
    return {"random": dict(random), "expert": dict(expert)}
