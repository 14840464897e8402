"""The compute table (the paper's Table 7): parameters, training time to a target score, inference time.

Per cell:

- trainable transformer parameters, from each run's ``params.json`` (:func:`lpdt.train.loop.write_params`);
- training wall time to reach the family's target score: the first eval-during-training record
  (``metrics.jsonl`` records with ``eval_return``) at or above the target gives a step; the time to
  it is the sum over logging windows of steps / ``steps_per_s`` (the throughput each training record
  logs, so it is training time, whatever else ran inside a window included). The target is
  ``--target FAMILY=SCORE`` or, by default, the final score of Prompt-DT in that family and setting
  (the paper's choice: a score every compared method reaches). Mean over the seeds that reached it,
  with how many did; ``n/a`` when none did or the runs have no such records. A run with a
  pre-training stage before its policy (Meta-DT's world model, CORRO's CVAE and encoder) adds that
  stage's seconds (the ``wm_train_s`` / ``stage_train_s`` records of its metrics);
- inference time: the wall time of one batched rollout (every test task × the eval episodes, one
  trajectory each, one model forward per step for all), mean over eval seeds and training seeds,
  from the eval file's ``timing``, plus the prompt choice before it where a method makes one at test
  time (Meta-DT's world-model scoring of the prompt windows, ``timing.prompt_s``);
- the devices the runs trained and evaluated on.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from lpdt.report.cells import Cell
from lpdt.report.load import RunRecord
from lpdt.runs import stage_seconds


def pretrain_seconds(run: RunRecord) -> float:
    """Seconds of the stages trained before the main one (:func:`lpdt.runs.stage_seconds`)."""
    return stage_seconds(run.metrics)


def time_to_target(run: RunRecord, target: float) -> float | None:
    """Training seconds until the first eval-during-training return ``>= target``; None if never or unknown."""
    hit = next((r["step"] for r in run.eval_records if float(r["eval_return"]) >= target), None)
    if hit is None:
        return None
    t, prev = pretrain_seconds(run), 0
    for rec in run.train_records:
        end = min(int(rec["step"]), int(hit))
        if end > prev:
            t += (end - prev) / float(rec["steps_per_s"])
        prev = int(rec["step"])
        if prev >= hit:
            return t
    return None  # the throughput records stop before the step that reached the target


def rollout_seconds(run: RunRecord) -> float | None:
    """Mean wall time of the batched rollout over eval seeds (None for eval files without ``timing``)."""
    timing = run.eval.get("timing")
    vals = timing.get("rollout_s") if isinstance(timing, dict) else None
    if not isinstance(vals, list) or not vals:
        return None
    extra = timing.get("prompt_s")  # a test-time prompt choice before the rollout (Meta-DT), one per seed
    try:
        roll = float(np.mean([float(v) for v in vals]))
        return roll + (float(np.mean([float(v) for v in extra])) if isinstance(extra, list) and extra else 0.0)
    except (TypeError, ValueError):
        return None


@dataclass
class ComputeRow:
    """One line of the compute table."""

    method: str
    family: str
    setting: str
    transformer_trainable: int | None
    trainable: int | None
    target: float | None
    target_source: str
    train_s: float | None
    reached: int
    n: int
    train_note: str
    inference_s: float | None
    inference_batch: str
    train_device: str
    eval_device: str
    has_transformer: bool = True
    """False for the context-based methods (CORRO, CSRO): the table shows all their trainable parameters."""


def _params(cell: Cell) -> tuple[int | None, int | None, bool]:
    """(trainable transformer parameters, all trainable parameters, whether the method has a transformer)."""
    ps = [r.params for r in cell.runs if r.params]
    if not ps:
        return None, None, True
    p = ps[0]
    has = int(p.get("transformer_total", 1)) > 0  # CORRO / CSRO: encoder + actor-critic, no transformer
    return int(p["transformer_trainable"]), (int(p["trainable"]) if "trainable" in p else None), has


def _devices(values: Sequence[str | None]) -> str:
    seen = sorted({v for v in values if v})
    return ", ".join(seen) if seen else "n/a"


def default_targets(cells: Sequence[Cell]) -> dict[tuple[str, str, float], float]:
    """(family, quality, ratio) -> the final mean score of the Prompt-DT cell there (``prompt-dt`` first)."""
    out: dict[tuple[str, str, float], float] = {}
    for c in sorted(cells, key=lambda c: (c.label != "prompt-dt", c.label)):
        if c.baseline:
            out.setdefault((c.family, c.quality, c.ratio), c.mean)
    return out


def compute_rows(cells: Sequence[Cell], targets: Mapping[str, float] | None = None) -> list[ComputeRow]:
    """The compute table's rows, one per cell (``targets``: family -> score, overriding the default)."""
    from lpdt.report.aggregate import setting_name

    targets = dict(targets or {})
    defaults = default_targets(cells)
    rows = []
    for c in cells:
        if c.family in targets:
            target, source = targets[c.family], "given"
        elif (c.family, c.quality, c.ratio) in defaults:
            target, source = defaults[(c.family, c.quality, c.ratio)], "Prompt-DT's final score"
        else:
            target, source = None, "none: no Prompt-DT cell here; pass --target FAMILY=SCORE"
        times = []
        if target is None:
            note = "no target"
        elif not any(r.eval_records for r in c.runs):
            note = "no eval-during-training records (train with train.eval_every)"
        else:
            times = [t for t in (time_to_target(r, target) for r in c.runs) if t is not None]
            note = "" if times else "target not reached"
        infer = [s for s in (rollout_seconds(r) for r in c.runs) if s is not None]
        ev = c.runs[0].eval
        batch = f"{len(ev.get('tasks') or c.runs[0].per_task)} tasks x {ev.get('episodes', '?')} episodes"
        tt, tr, has_transformer = _params(c)
        rows.append(ComputeRow(
            method=c.label, family=c.family, setting=setting_name(c.quality, c.ratio), transformer_trainable=tt,
            trainable=tr, target=target, target_source=source, train_s=float(np.mean(times)) if times else None,
            reached=len(times), n=c.n, train_note=note, inference_s=float(np.mean(infer)) if infer else None,
            inference_batch=batch if infer else "no timing in the eval files (re-evaluate)",
            train_device=_devices([(r.params or {}).get("device") for r in c.runs]),
            eval_device=_devices([(r.eval.get("timing") or {}).get("device") for r in c.runs]),
            has_transformer=has_transformer,
        ))
    return rows


def rows_to_json(rows: Sequence[ComputeRow]) -> list[dict[str, Any]]:
    return [asdict(r) for r in rows]


def fmt_duration(seconds: float | None) -> str:
    """``3.8h`` / ``12.5min`` / ``41.2s`` (``n/a`` for None)."""
    if seconds is None:
        return "n/a"
    if seconds >= 3600:
        return f"{seconds / 3600:.1f}h"
    if seconds >= 60:
        return f"{seconds / 60:.1f}min"
    return f"{seconds:.1f}s"
