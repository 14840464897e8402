"""The run-folder protocol: what a run folder holds, how it is named, and how it is read back.

A run lives in ``<runs_dir>/<name>/``:

- ``config.yaml`` — the resolved config it trained with (:func:`read_run_config` reads it back through
  :func:`lpdt.config.saved_run_config`, so options newer than the run take the value the run had);
- ``run.json`` — :class:`RunInfo`, the data-dependent facts needed to rebuild the model and act;
- ``params.json`` — parameter counts and the training device (:data:`PARAMS_FILE`, written by the
  learner's :meth:`~lpdt.learners.Learner.param_counts` through :func:`lpdt.train.loop.write_params`);
- ``metrics.jsonl`` — one JSON record per logged step (:func:`read_metrics`);
- ``checkpoints/`` (and a learner's stage folders, e.g. ``worldmodel/checkpoints/``) and ``eval/*.json``.

Checkpoints (``lpdt.runs.checkpoint``) are part of the protocol. Every reader of a run — ``lpdt eval``, resume,
the sweep's done-check, the report — goes through this package, which imports no training, evaluation or method
code (the learner that rebuilds a run's model comes from :mod:`lpdt.registry`), so ``train/loop.py``,
``eval/evaluate.py``, the stage runner and every method import it without importing each other.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import yaml

from lpdt.config import Config, config_from_dict, legacy_values, parse_yaml, saved_run_config, to_dict
from lpdt.errors import DataError, LpdtError
from lpdt.registry import foreign_sections, get_learner
from lpdt.registry import resume_keys as _registry_resume_keys

if TYPE_CHECKING:
    from torch import nn

PARAMS_FILE = "params.json"
"""Parameter counts of a run and its training device (the compute table's input)."""


@dataclass
class RunInfo:
    """Data-dependent facts a run needs to rebuild its model and act (stored in run.json)."""

    family: str
    obs_dim: int
    act_dim: int
    max_timestep: int
    train_tasks: list[int]
    rtg_scale: float
    action_high: list[float]
    norm: dict[str, list[float]]
    action_low: list[float] | None = None
    """None (run.json of older versions): ``-action_high``."""
    task_params: dict[str, dict[str, Any]] = field(default_factory=dict)
    """Task id (str) -> parameters of every task of the family at training time (empty in old runs)."""
    tasks_file: dict[str, str] | None = None
    """``{"path", "sha256"}`` of the task-parameter file (``family_tasks``), None for seeded tasks."""
    data_digests: list[str] = field(default_factory=list)
    """:func:`lpdt.data.storage.episodes_digest` of the training episodes and prompt sets, once per dataset the
    run trained on, in order: one entry for a run that trained on one dataset throughout, a second when it was
    resumed on data that differ (collected again, e.g. on another CPU type); :data:`UNKNOWN_DATA` first when it
    was resumed from a run.json older than this field; empty in such older runs."""
    amp: str = ""
    """The precision the training steps ran in, ``bf16`` or ``none`` (``train.amp`` resolved on the machine that
    started the run, :func:`lpdt.utils.resolve_amp`; a resume keeps it); empty in runs older than this field."""

    def to_json(self) -> dict[str, Any]:
        return dict(self.__dict__)


UNKNOWN_DATA = "unknown"
"""``RunInfo.data_digests`` entry of the data a run trained on before runs recorded their data's digest."""


#: keys that do not change what a run learns: left out of the config hash of default run names
_NAME_HASH_SKIP = ("name", "method", "runs_dir", "device", "collect", "eval", "train.seed", "train.steps",
                   "train.log_every", "train.ckpt_every", "train.tensorboard", "train.wandb", "train.wandb_project",
                   "train.eval_every")


RESUME_KEYS = ("train.steps", "train.log_every", "train.ckpt_every", "train.eval_every", "train.tensorboard",
               "train.wandb", "train.wandb_project", "train.wandb_mode", "train.compile", "device", "data_dir")
"""Config keys an override may change when a run is resumed (besides ``eval.*`` and ``collect.*``, which
training does not read, and the keys each method registers as its ``resume_keys``: its stages' budgets and
logging, :func:`resume_keys`): how long it trains, how it logs, where its data lives; nothing that changes
what the steps already taken would have been. A stage's budget is checked by its stage (it refuses once the
main stage has begun)."""


def resume_keys() -> tuple[str, ...]:
    """Every key a resume may change besides ``eval.*`` and ``collect.*``: :data:`RESUME_KEYS`, then each
    registered method's (:func:`lpdt.registry.resume_keys`)."""
    return RESUME_KEYS + _registry_resume_keys()


def resume_may_change(key: str) -> bool:
    """Whether a resume may change config key ``key`` (dotted): :func:`resume_keys`, ``eval.*``, ``collect.*``."""
    return key in resume_keys() or key.startswith(("eval.", "collect."))


def config_hash(cfg: Config, length: int = 6) -> str:
    """A short hash of everything in ``cfg`` that shapes training, except the training seed.

    Runs that differ only in their seed share it (so seeds group into one cell); any other
    difference (``train.lr``, a LoRA rank, the data ratio ...) gives another hash. ``train.steps``
    is left out so that a longer budget continues the same run, and so is ``method`` (a label). The
    ``model.<section>`` options of other learners (Meta-DT's ``model.metadt``, CORRO's ``model.corro`` ...)
    shape nothing this run does and are left out too, so adding a learner renames no run.
    """

    d = to_dict(cfg)
    for key, legacy in legacy_values().items():  # an option at the value runs had before it existed: old names
        *path, name = key.split(".")
        node = d
        for part in path:
            node = node.get(part, {})
        if name in node and node[name] == legacy:
            node.pop(name)
    for sec in foreign_sections(cfg.model.variant):
        d["model"].pop(sec, None)
    for key in _NAME_HASH_SKIP:
        node, *rest = key.split(".")
        if rest:
            d.get(node, {}).pop(rest[0], None)
        else:
            d.pop(node, None)
    blob = json.dumps(d, sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()[:length]


def run_name(cfg: Config) -> str:
    """A readable default run name: family, model (the learner's tag), data, config hash, seed.

    The hash (:func:`config_hash`) makes names unique per config: two runs that differ only in
    ``train.lr`` get two folders instead of colliding.
    """
    if cfg.name:
        return cfg.name
    t = cfg.train
    fam = cfg.family.replace("/", "-")
    return f"{fam}_{get_learner(cfg).run_tag(cfg)}_{t.quality}-r{t.ratio}_{config_hash(cfg)}_s{t.seed}"


def stage_seconds(records: list[dict[str, Any]]) -> float:
    """Seconds of the stages a run trained before its main one, from its metrics records: Meta-DT's world
    model, CORRO's CVAE and encoder: each stage's last ``stage_train_s`` (``wm_train_s`` in Meta-DT's runs before
    the shared stage runner, :mod:`lpdt.learners.stage`); 0 without any."""
    stages: dict[str, float] = {}
    for r in records:
        for key in ("stage_train_s", "wm_train_s"):  # wm_train_s: Meta-DT's world model before the shared runner
            if isinstance(r.get(key), (int, float)):
                stages[str(r.get("stage"))] = float(r[key])
    return sum(stages.values())


def evaluated_short_of_budget(ev: dict[str, Any], train_steps: int) -> int | None:
    """The step an eval file (of ``last``) evaluated where it is short of the run's ``train.steps``; None where it is
    not, or where the file records no step (older eval files). A sweep that trains a cell on to a longer budget
    writes the longer ``train.steps`` into its config at resume, before the new evaluation exists: until then the
    old file is of the shorter budget, so the cell is not done (``lpdt.sweep.cell_state``), the report notes it, and
    ``scripts/export_results.sh`` skips it."""
    step = ev.get("step")
    if str(ev.get("checkpoint", "last")) != "last" or not isinstance(step, int) or isinstance(step, bool):
        return None
    return step if step < int(train_steps) else None


def read_metrics(path: str | Path) -> list[dict[str, Any]]:
    """The records of a ``metrics.jsonl``; a torn or garbled line (a kill mid-write) is skipped."""
    out = []
    p = Path(path)
    if not p.is_file():
        return out
    for ln in p.read_text().splitlines():
        try:
            rec = json.loads(ln)
        except json.JSONDecodeError:
            continue
        if isinstance(rec, dict) and isinstance(rec.get("step"), int):
            out.append(rec)
    return out


CONFIG_MARKER = "# lpdt run config:"
"""The first line of every ``config.yaml`` lpdt writes: how many keys follow and a digest of their names, so that a
reader tells a complete config (every key the writing version had) from a damaged one (a file cut short, a section
lost), which it must never mend with defaults. Configs written before the marker have none and are read as
before."""


def flat_keys(d: dict[str, Any], prefix: str = "") -> list[str]:
    """The dotted keys of a nested config dict (``train.lr``, ``model.backbone.lora_r`` ...)."""
    out: list[str] = []
    for k, v in d.items():
        out += flat_keys(v, f"{prefix}{k}.") if isinstance(v, dict) and v else [f"{prefix}{k}"]
    return out


def _keys_digest(keys: list[str]) -> str:
    return hashlib.sha256("\n".join(sorted(keys)).encode()).hexdigest()[:16]


def config_file_text(d: dict[str, Any]) -> str:
    """A run's ``config.yaml``: the marker line (:data:`CONFIG_MARKER`), then the YAML of ``d``."""
    keys = flat_keys(d)
    return (f"{CONFIG_MARKER} {len(keys)} keys, names {_keys_digest(keys)} (a file with fewer is damaged)\n"
            + yaml.safe_dump(d, sort_keys=False))


def check_complete_config(path: Path, text: str, data: dict[str, Any]) -> None:
    """A DataError where ``text`` (the file at ``path``, parsed to ``data``) carries the marker of
    :func:`config_file_text` but not all the keys it counts: one line saying which are missing and how to restore
    the file. Files without the marker (older runs) pass."""
    first = text.split("\n", 1)[0]
    if not first.startswith(CONFIG_MARKER):
        return
    try:
        n = int(first[len(CONFIG_MARKER):].split()[0])
        digest = first.split("names ", 1)[1].split()[0]
    except (IndexError, ValueError):
        raise DataError(f"{path}: its first line {first!r} is damaged; restore the file (e.g. from results/ or git) "
                        "or delete the run folder to train it again") from None
    have = flat_keys(data)
    if len(have) == n and _keys_digest(have) == digest:
        return
    now = flat_keys(to_dict(Config()))
    known = _keys_digest(now) == digest  # written by this version: the missing keys are exactly these
    missing = sorted(set(now) - set(have)) if known else []
    what = (f"{len(missing)} key(s) missing: {', '.join(missing[:6])}{' ...' if len(missing) > 6 else ''}" if missing
            else f"it holds {len(have)} of the {n} keys lpdt wrote")
    raise DataError(f"{path}: damaged ({what}); lpdt does not fill in a run's missing settings with defaults. Restore "
                    "the file (e.g. from results/ or git, where the run was committed) or delete the run folder to "
                    "train it again")


def read_saved_config(run_dir: str | Path) -> dict[str, Any]:
    """A run's ``config.yaml`` as saved (a dict, no defaults filled in); a DataError when it is missing."""
    path = Path(run_dir) / "config.yaml"
    if not path.is_file():
        raise DataError(f"{str(run_dir)!r} is not an lpdt run folder (no config.yaml); train one with `lpdt train`")
    try:
        text = path.read_text()
        data = parse_yaml(text) or {}
    except (yaml.YAMLError, OSError, UnicodeDecodeError) as e:
        raise DataError(f"{path}: not valid YAML ({str(e).splitlines()[0]}); the run's config is damaged: "
                        "restore it (e.g. from results/ or git) or delete the run folder to train it again") from None
    if not isinstance(data, dict):
        raise DataError(f"{path}: not a config mapping; restore it or delete the run folder to train it again")
    check_complete_config(path, text, data)
    try:  # valid YAML, but not a config (a section overwritten by a value, a garbled key ...)
        config_from_dict(saved_run_config(data))
    except LpdtError as e:
        raise DataError(f"{path}: not a valid run config ({e}); restore it (e.g. from results/ or git) or delete "
                        "the run folder to train it again") from None
    return data


def read_run_config(run_dir: str | Path) -> Config:
    """A run's config as it trained: ``config.yaml`` through :func:`lpdt.config.saved_run_config`."""
    return config_from_dict(saved_run_config(read_saved_config(run_dir)))


def read_run_info(run_dir: str | Path) -> RunInfo:
    """A run's :class:`RunInfo` (``run.json``)."""
    path = Path(run_dir) / "run.json"
    if not path.is_file():
        raise DataError(f"{str(run_dir)!r} is not an lpdt run folder (no run.json); train one with `lpdt train`")
    fix = ("restore it (e.g. from results/ or git), or rewrite it from the run's data with "
           f"`lpdt train --resume {run_dir}`")
    try:
        data = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError, OSError) as e:
        raise DataError(f"{path} is damaged (not valid JSON: {e}); {fix}") from None
    try:
        return RunInfo(**data)
    except TypeError as e:  # not an object, or keys missing / unknown
        raise DataError(f"{path} is damaged (not a run description: {e}); {fix}") from None


def load_run(
    run_dir: str | Path, checkpoint: str | int = "last", device: str = "cpu"
) -> tuple[nn.Module, Config, RunInfo]:
    """Rebuild a trained model exactly from its run folder (its learner builds it; the checkpoint's
    tensors are loaded with :func:`lpdt.runs.checkpoint.load_model_state`, which refuses a mismatch)."""
    from lpdt.runs.checkpoint import find_checkpoint, load_model_state

    run_dir = Path(run_dir)
    if not (run_dir / "config.yaml").is_file() or not (run_dir / "run.json").is_file():
        raise DataError(
            f"{str(run_dir)!r} is not an lpdt run folder (no config.yaml/run.json); train one with `lpdt train`"
        )
    cfg = read_run_config(run_dir)
    info = read_run_info(run_dir)
    model = get_learner(cfg).build_model(cfg, info)
    load_model_state(model, find_checkpoint(run_dir, checkpoint))
    return model.to(device).eval(), cfg, info
