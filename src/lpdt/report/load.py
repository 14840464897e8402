"""Read evaluated runs for a report: eval file, config, metrics and parameter counts of every run.

A run folder ``<runs_dir>/<name>/`` holds ``config.yaml``, ``metrics.jsonl``, ``params.json``
(trainable parameter counts, written by the training loop) and ``eval/<checkpoint>.json``
(:func:`lpdt.eval.evaluate.evaluate_run`). :func:`load_runs` reads every run it can and, for
every file it cannot use, says so in one line naming the file (``Loaded.skipped``); nothing is
dropped silently.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from lpdt.config import Config, config_from_dict, parse_yaml, saved_run_config, to_dict
from lpdt.errors import DataError, LpdtError
from lpdt.report.stats import task_means
from lpdt.runs import (
    PARAMS_FILE,
    UNKNOWN_DATA,
    check_complete_config,
    evaluated_short_of_budget,
    read_metrics,
    read_run_info,
)


@dataclass
class RunRecord:
    """One evaluated run, as the report sees it."""

    name: str
    path: Path
    """The run folder."""
    eval_path: Path
    cfg: Config
    eval: dict[str, Any]
    """The eval file as saved."""
    per_task: dict[str, float]
    """Mean return per test task over eval episodes and eval seeds."""
    score: float
    """Mean of ``per_task`` (the run's score)."""
    metrics: list[dict[str, Any]] = field(default_factory=list)
    params: dict[str, Any] | None = None
    data_digests: list[str] = field(default_factory=list)
    """run.json's ``data_digests`` (the data it trained on; empty when run.json predates them or is unreadable)."""
    amp: str = ""
    """run.json's ``amp``: the precision its training steps ran in (``bf16`` | ``none``; empty in older runs, which
    ran as their ``train.amp`` says: float32 on a CPU)."""

    @property
    def train_seed(self) -> int:
        return int(self.cfg.train.seed)

    @property
    def eval_records(self) -> list[dict[str, Any]]:
        """Eval-during-training records (``{"step", "eval_return", "eval_per_task"}``), by step."""
        recs = [r for r in self.metrics if _number(r.get("eval_return"))]
        return sorted(recs, key=lambda r: r["step"])

    @property
    def train_records(self) -> list[dict[str, Any]]:
        """Training-step records that carry a throughput (``steps_per_s``), by step."""
        recs = [r for r in self.metrics if _number(r.get("steps_per_s")) and r["steps_per_s"] > 0]
        return sorted(recs, key=lambda r: r["step"])


@dataclass
class Loaded:
    """What :func:`load_runs` found."""

    runs: list[RunRecord]
    skipped: list[str]
    """One line per file (or run) left out of the report: the file and why."""
    notes: list[str]
    """Runs that are reported but with a caveat (e.g. unreadable metrics lines)."""


def _number(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(float(x))


def check_eval(data: Any) -> None:
    """Raise ValueError naming the first thing an eval file lacks (a partial or foreign file)."""
    if not isinstance(data, dict):
        raise ValueError("it is not a JSON object")
    for key, kind in (("run", str), ("family", str), ("seeds", list)):
        if not isinstance(data.get(key), kind):
            raise ValueError(f"key {key!r} is missing or not a {kind.__name__}")
    if not data["seeds"]:
        raise ValueError("it has no evaluation seeds")
    for i, s in enumerate(data["seeds"]):
        pt = s.get("per_task") if isinstance(s, dict) else None
        if not isinstance(pt, dict) or not pt:
            raise ValueError(f"seeds[{i}] has no per_task returns")
        bad = [k for k, v in pt.items() if not _number(v)]
        if bad:
            raise ValueError(f"seeds[{i}].per_task[{bad[0]!r}] is not a finite number")


def _read_json(path: Path) -> Any:
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as e:
        raise ValueError(f"not valid JSON ({e.msg} at line {e.lineno}, column {e.colno})") from None
    except (OSError, UnicodeDecodeError) as e:
        raise ValueError(f"unreadable ({e})") from None


def read_config(path: Path) -> Config:
    """A run's ``config.yaml`` as a :class:`Config`; a missing, garbled or foreign file is a DataError naming it."""
    if not path.is_file():
        raise DataError(f"{path}: missing (every run folder has its config.yaml; was the run moved?)")
    try:
        text = path.read_text()
        data = parse_yaml(text)
    except (yaml.YAMLError, OSError, UnicodeDecodeError) as e:
        raise DataError(f"{path}: not valid YAML ({str(e).splitlines()[0]})") from None
    if not isinstance(data, dict):
        raise DataError(f"{path}: not a config mapping")
    check_complete_config(path, text, data)
    try:
        return config_from_dict(saved_run_config(data))
    except LpdtError as e:
        raise DataError(f"{path}: {e}") from None


def _newer_checkpoint(run_dir: Path, ev: dict[str, Any]) -> int | None:
    """The step of a run's newest checkpoint where it is newer than the one its eval file (of ``last``) evaluated
    (the eval file's ``step``); None otherwise, or where either is not known (older eval files; copies of runs
    without checkpoints, as under ``results/``)."""
    if str(ev.get("checkpoint", "last")) != "last" or not isinstance(ev.get("step"), int):
        return None
    try:  # the pointer itself (lpdt.runs.checkpoint's reader would import torch into the report)
        last = json.loads((run_dir / "checkpoints" / "last.json").read_text())["step"]
    except (OSError, ValueError, KeyError, TypeError):
        return None
    return last if isinstance(last, int) and last > ev["step"] else None


def _read_metrics(path: Path, notes: list[str]) -> list[dict[str, Any]]:
    if not path.is_file():
        return []
    try:
        lines = [ln for ln in path.read_text().splitlines() if ln.strip()]
    except (OSError, UnicodeDecodeError) as e:
        notes.append(f"{path}: unreadable ({e}); its learning curve and training time are left out")
        return []
    recs = read_metrics(path)
    if len(recs) < len(lines):
        notes.append(f"{path}: {len(lines) - len(recs)} of {len(lines)} line(s) are not metric records and "
                     "were ignored (torn or garbled)")
    return recs


def _read_params(path: Path, notes: list[str]) -> dict[str, Any] | None:
    if not path.is_file():
        return None
    try:
        data = _read_json(path)
        if not isinstance(data, dict) or not _number(data.get("transformer_trainable")):
            raise ValueError("no 'transformer_trainable' count")
    except ValueError as e:
        notes.append(f"{path}: {e}; its parameter count is left out")
        return None
    return data


def load_run(run_dir: Path, checkpoint: str = "last") -> tuple[RunRecord, list[str]]:
    """One run; a DataError (one line naming the file) when its eval file or config cannot be used."""
    ev_path = run_dir / "eval" / f"{checkpoint}.json"
    try:
        data = _read_json(ev_path)
        check_eval(data)
        per_task = task_means(data["seeds"])
    except ValueError as e:
        raise DataError(f"{ev_path}: {e}; re-run `lpdt eval {run_dir}`") from None
    cfg = read_config(run_dir / "config.yaml")
    notes: list[str] = []
    newer = _newer_checkpoint(run_dir, data)
    if newer is not None:
        notes.append(f"{ev_path}: evaluates step {data['step']}, but the run has trained on to step {newer} since; "
                     f"evaluate it again: lpdt eval {run_dir}")
    elif (short := evaluated_short_of_budget(data, cfg.train.steps)) is not None:
        notes.append(f"{ev_path}: evaluates step {short} of the run's train.steps {cfg.train.steps} (trained on to a "
                     f"longer budget and not evaluated since): finish it, e.g. re-run its sweep")
    rec = RunRecord(
        name=run_dir.name, path=run_dir, eval_path=ev_path, cfg=cfg, eval=data, per_task=per_task,
        score=float(sum(per_task.values()) / len(per_task)),
        metrics=_read_metrics(run_dir / "metrics.jsonl", notes), params=_read_params(run_dir / PARAMS_FILE, notes),
        **_read_info(run_dir),
    )
    return rec, notes


def _read_info(run_dir: Path) -> dict[str, Any]:
    """``data_digests`` and ``amp`` of a run's run.json (:func:`lpdt.runs.read_run_info`); empty when it has none
    or cannot be read (the report needs them only for notes: :func:`data_notes`, the precision)."""
    try:
        info = read_run_info(run_dir)
    except DataError:
        return {"data_digests": [], "amp": ""}
    return {"data_digests": [str(d) for d in info.data_digests], "amp": str(info.amp)}


def data_notes(records: Sequence[RunRecord]) -> list[str]:
    """Notes on runs that learnt from different data where the report compares them as if on the same.

    Runs with the same family, ``data_dir``, ``train.quality`` and ``train.ratio`` read the same datasets by
    name; when their recorded digests (:func:`lpdt.data.storage.episodes_digest`) differ, the data were collected
    again between them (on another CPU type the same preset gives float-different episodes), and one note names
    each digest's runs; so for the test tasks' prompt sets of their eval files (``prompt_digest``). A run resumed
    on other data than it started on gets a note of its own. Runs without a digest (older than it) cannot be
    compared: where they sit beside runs that record one, a note says the report cannot tell whether they learnt
    from the same collection.
    """
    notes: list[str] = []
    train: dict[tuple[Any, ...], dict[str, list[str]]] = {}
    unrecorded: dict[tuple[Any, ...], list[str]] = {}
    prompts: dict[tuple[Any, ...], dict[str, list[str]]] = {}
    for r in records:
        known = [d for d in r.data_digests if d != UNKNOWN_DATA]
        if len(set(known)) > 1:
            notes.append(f"run {r.name} trained on {len(set(known))} different datasets: it was resumed on data "
                         f"collected again ({' -> '.join(d[:8] for d in known)})")
        key = (r.cfg.family, str(r.cfg.data_dir), f"{r.cfg.train.quality} data, ratio {r.cfg.train.ratio}")
        if known:
            train.setdefault(key, {}).setdefault(known[-1], []).append(r.name)
        else:
            unrecorded.setdefault(key, []).append(r.name)
        if isinstance(r.eval.get("prompt_digest"), str):
            key = (r.eval.get("family", r.cfg.family), str(r.cfg.data_dir), "test tasks' prompt sets")
            prompts.setdefault(key, {}).setdefault(r.eval["prompt_digest"], []).append(r.name)
    for what, groups in (("trained on", train), ("were evaluated with", prompts)):
        for (family, data_dir, which), by_digest in groups.items():
            if len(by_digest) < 2:
                continue
            parts = []
            for digest, names in sorted(by_digest.items(), key=lambda kv: (-len(kv[1]), kv[0])):
                shown = ", ".join(sorted(names)[:3]) + (f" and {len(names) - 3} more" if len(names) > 3 else "")
                parts.append(f"{digest[:8]}: {len(names)} run(s) ({shown})")
            notes.append(f"{family} ({which}, {data_dir}): its runs {what} {len(by_digest)} different collections "
                         f"of the same datasets -- {'; '.join(parts)}; the data were collected again between them "
                         "(e.g. on another CPU type), so their scores differ by the data too")
    for key, names in sorted(unrecorded.items()):
        if key in train:
            family, data_dir, which = key
            digests = ", ".join(d[:8] for d in sorted(train[key]))
            notes.append(f"{family} ({which}, {data_dir}): {sum(len(v) for v in train[key].values())} run(s) record "
                         f"the collection they learnt from ({digests}) and {len(names)} older run(s) do not "
                         f"({', '.join(sorted(names)[:3])}{' ...' if len(names) > 3 else ''}): the report cannot "
                         "tell whether they learnt from the same data (scripts/record_data_digests.py RUN... writes "
                         "the older runs' digests where the data on disk are theirs)")
    return notes


def _run_dirs(root: Path) -> list[Path]:
    """Run folders at or under ``root`` (any depth: ``lpdt sweep`` nests runs under the sweep's name)."""
    found = {p.parent for p in root.rglob("config.yaml")} | {p.parent.parent for p in root.rglob("eval/*.json")}
    return sorted(p for p in found if not any(part.startswith(".") for part in p.relative_to(root).parts))


def load_runs(runs_dirs: Sequence[str | Path], checkpoint: str = "last") -> Loaded:
    """Every run under ``runs_dirs`` (folders of runs, or run folders) with an ``eval/<checkpoint>.json``."""
    runs: list[RunRecord] = []
    skipped: list[str] = []
    notes: list[str] = []
    seen: set[Path] = set()
    for d in runs_dirs:
        root = Path(d)
        if not root.is_dir():
            skipped.append(f"{root}: no such folder of runs")
            continue
        for run_dir in _run_dirs(root):
            if run_dir.resolve() in seen:
                continue
            seen.add(run_dir.resolve())
            if not (run_dir / "eval" / f"{checkpoint}.json").is_file():
                if (run_dir / "config.yaml").is_file():
                    others = sorted(p.stem for p in (run_dir / "eval").glob("*.json")) if (run_dir / "eval").is_dir() \
                        else []
                    extra = f" (it has {', '.join(others)}: pass --checkpoint)" if others else ""
                    skipped.append(f"{run_dir}: not evaluated at checkpoint {checkpoint!r}{extra}; "
                                   f"run `lpdt eval {run_dir}`")
                continue
            try:
                rec, run_notes = load_run(run_dir, checkpoint)
            except DataError as e:
                skipped.append(str(e))
                continue
            runs.append(rec)
            notes.extend(run_notes)
    return Loaded(runs, skipped, [*notes, *data_notes(runs)])


def flat_config(cfg: Config) -> dict[str, Any]:
    """``{"section.key": value}`` of a config (lists as tuples, so values are hashable)."""
    out: dict[str, Any] = {}

    def walk(node: dict[str, Any], prefix: str) -> None:
        for k, v in node.items():
            if isinstance(v, dict):
                walk(v, f"{prefix}{k}.")
            else:
                out[f"{prefix}{k}"] = tuple(v) if isinstance(v, list) else v

    walk(to_dict(cfg), "")
    return out


CELL_EXCLUDED = ("name", "method", "runs_dir", "device", "train.seed", "train.log_every", "train.ckpt_every",
                 "train.tensorboard", "train.wandb", "train.wandb_project", "train.wandb_mode", "train.eval_every")
"""Config keys that do not make runs different experiments (the seed is what a cell varies over; the
rest is where and how a run was logged; ``method`` is the cell's label, not its experiment). The ``collect.*``
section is left out too (the data a run
used is named by ``data_dir``, ``family``, ``train.quality`` and ``train.ratio``), and ``eval.*`` is
replaced by the protocol its eval file records."""


def cell_config(rec: RunRecord) -> dict[str, Any]:
    """What makes a run's experiment: its config minus :data:`CELL_EXCLUDED` (name, runs folder, training
    seed, logging) and ``collect.*``, with the evaluation protocol of its eval file in place of ``eval.*``.

    The backbone's ``init_seed`` is left out too when it is the training seed (its default, resolved
    into config.yaml at training time); a fixed init seed shared by all seeds stays in.
    """
    flat = flat_config(rec.cfg)
    out = {k: v for k, v in flat.items()
           if k not in CELL_EXCLUDED and not k.startswith("eval.") and not k.startswith("collect.")}
    if out.get("model.backbone.init_seed") in (None, flat["train.seed"]):
        out.pop("model.backbone.init_seed", None)
    ev = rec.eval
    for k in ("tasks", "target", "episodes", "checkpoint", "prompt", "rein_inference", "select_candidates",
              "select_episodes"):
        if k in ev:
            out[f"eval.{k}"] = tuple(ev[k]) if isinstance(ev[k], list) else ev[k]
    out["eval.seeds"] = tuple(s.get("seed") for s in ev["seeds"])
    return out
