"""``lpdt data import {metadt,promptdt,npz} DIR``: foreign datasets into ordinary lpdt Minari datasets + manifest.

Every importer first reads and checks all its files (nothing is written when one is corrupt or
belongs to other tasks), then writes one Minari dataset per (task, quality) with
:func:`lpdt.data.storage.write_task_dataset`, rewrites the manifest
(:func:`~lpdt.data.storage.write_manifest`, the import recorded under ``"imports"``) and computes
the normalised-score references (:mod:`lpdt.data.references`) of the imported tasks that have
expert data. Train and eval then read the data like collected data.

Layouts matched:

* **Meta-DT** (NJU-RL/Meta-DT, ``datasets/<Env>/``): ``DIR/task_goals.{npy,pkl}`` and
  ``DIR/<quality>/dataset_task_{i}.pkl`` (data), ``DIR/<quality>/dataset_task_prompt{i}.pkl``
  (prompt trajectories), optionally ``DIR/<quality>/task_info.json``; ``DIR`` may also be the
  quality folder itself. Each task's goal in the task file must equal the family's (config
  ``family_tasks=<that file>`` makes the family use Meta-DT's tasks). See :mod:`lpdt.data.metadt_import`.
* **Prompt-DT** (mxu34/prompt-dt, ``data/<env>/``, read by its ``load_data_prompt``):
  ``DIR/<env>-<task>-<quality>.pkl`` (a pickled list of trajectory dicts with ``observations``,
  ``actions``, ``rewards``, ``next_observations``, ``terminals`` or ``dones``) and the prompt
  trajectories ``DIR/<env>-<task>-prompt-expert.pkl``, e.g. ``cheetah_vel-3-expert.pkl`` and
  ``cheetah_vel-3-prompt-expert.pkl``. Its task parameters live in ``config/<env>/
  config_<env>_task{i}.pkl`` (a pickled one-element list, e.g. ``[{'velocity': 1.3}]``); given
  that folder (``tasks_dir``) they are checked against the family's, else a warning says they
  were not checked.
* **npz**: what ``lpdt data export --format npz`` writes (:mod:`lpdt.data.export`).

Unpickling executes arbitrary code: the pickle importers warn, once per import; only import
files you trust.
"""

from __future__ import annotations

import json
import re
import time
import warnings
from pathlib import Path
from typing import TYPE_CHECKING, Any

from lpdt.data.layout import MANIFEST_FILE, PROMPT, QUALITIES, family_dir
from lpdt.data.storage import Episode
from lpdt.errors import ConfigError, DataError

if TYPE_CHECKING:
    from lpdt.envs.base import TaskFamily

FORMATS = ("metadt", "promptdt", "npz")
_METADT_DATA = re.compile(r"^dataset_task_(\d+)\.pkl$")
_METADT_PROMPT = re.compile(r"^dataset_task_prompt(\d+)\.pkl$")
_PDT_DATA = re.compile(r"^(?P<env>.+?)-(?P<task>\d+)-(?P<quality>[A-Za-z_]+)\.pkl$")
_PDT_PROMPT = re.compile(r"^(?P<env>.+?)-(?P<task>\d+)-prompt-(?P<quality>[A-Za-z_]+)\.pkl$")
#: one planned dataset: (task, lpdt quality, source file, provenance record)
Plan = list[tuple[int, str, Path, dict[str, Any]]]


def _check_quality(quality: str) -> None:
    if quality not in QUALITIES:
        raise ConfigError(f"--quality {quality!r} is not a dataset quality; use one of {', '.join(QUALITIES)} "
                          "(prompt sets are imported with the data)")


def _pickle_warning(src: Path) -> None:
    warnings.warn(f"importing pickles from {src}: unpickling can execute arbitrary code; only import files you trust",
                  UserWarning, stacklevel=3)


def _task_of(fam: TaskFamily, task: int, file: Path) -> int:
    try:
        fam.check_task(task)
    except ValueError as e:
        raise DataError(f"{file}: {e}; import with the family the data belongs to (family=...)") from None
    return int(task)


def _want_prompt(data_dir: str | Path, fam: TaskFamily, task: int, quality: str) -> bool:
    """Prompt files come along with expert data, or when the task has no prompt set yet."""
    from lpdt.data.storage import dataset_info

    return quality == "expert" or dataset_info(data_dir, fam.name, task, PROMPT) is None


def _read_all(plan: Plan, reader: Any, fam: TaskFamily) -> list[tuple[int, str, list[Episode], dict[str, Any]]]:
    """Read and shape-check every planned file before anything is written (a bad file stops the import cleanly)."""
    out = []
    for t, q, path, rec in plan:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # warned once for the whole import
            eps = reader(path, t)
        if not eps:
            raise DataError(f"{path} holds no episodes; remove it from {path.parent} or re-export it")
        for i, e in enumerate(eps):
            n = len(e.rewards)
            if n == 0 or e.observations.shape != (n, fam.obs_dim) or e.actions.shape != (n, fam.act_dim):
                raise DataError(
                    f"{path}: episode {i} has observations {e.observations.shape}, actions {e.actions.shape}, "
                    f"rewards ({n},); family {fam.name!r} needs [T, {fam.obs_dim}], [T, {fam.act_dim}], [T] with "
                    "T >= 1 — is this data of another family? (family=...)"
                )
        out.append((t, q, eps, rec))
    return out


def _finish(data_dir: str | Path, fam: TaskFamily, got: list[tuple[int, str, list[Episode], dict[str, Any]]],
            record: dict[str, Any]) -> dict[str, Any]:
    """Write the datasets, the manifest (with the import recorded) and the references; returns a summary."""
    from lpdt.data.references import reference_returns
    from lpdt.data.storage import dataset_info, write_manifest, write_task_dataset

    for t, q, eps, rec in got:
        write_task_dataset(data_dir, fam, t, q, eps, rec)
    old: dict[str, Any] = {}
    path = family_dir(data_dir, fam.name) / MANIFEST_FILE
    if path.is_file():
        try:
            old = json.loads(path.read_text())
        except (OSError, ValueError):
            old = {}
    record = {**record, "datasets": len(got), "when": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
    extra = {k: old[k] for k in ("sac_steps", "fingerprint") if k in old}
    extra["imports"] = [*(old.get("imports") or []), record]
    write_manifest(data_dir, fam, old.get("collect") or {"source": f"{record['format']} import"}, extra=extra)
    tasks = sorted({t for t, _, _, _ in got})
    with_expert = [t for t in tasks if dataset_info(data_dir, fam.name, t, "expert") is not None]
    if with_expert:
        reference_returns(data_dir, fam, with_expert)
    return {"datasets": [(t, q, len(eps)) for t, q, eps, _ in got], "tasks": tasks, "references": with_expert}


def _prepare(data_dir: str | Path, fam: TaskFamily) -> None:
    """Refuse to mix the import into data of other task parameters."""
    from lpdt.data.storage import check_task_params

    check_task_params(data_dir, fam)


def import_metadt_dir(src: str | Path, data_dir: str | Path, fam: TaskFamily, quality: str = "expert",
                      goals_file: str | Path | None = None) -> dict[str, Any]:
    """Import Meta-DT's datasets of one quality (and their prompt files) from ``src`` (see module docstring)."""
    from lpdt.data.metadt_import import check_goals, find_goals_file, read_metadt_pickle, source_record

    _check_quality(quality)
    src = Path(src)
    qdir = src / quality if (src / quality).is_dir() else src
    if not qdir.is_dir():
        raise DataError(f"no folder {src}; give Meta-DT's datasets/<Env> folder (or its <quality> subfolder)")
    found = {int(m.group(1)): p for p in qdir.iterdir() if (m := _METADT_DATA.match(p.name))}
    if not found:
        raise DataError(f"no Meta-DT data files (dataset_task_<i>.pkl) in {qdir}; give Meta-DT's datasets/<Env> "
                        f"folder holding {quality}/dataset_task_<i>.pkl")
    prompts = {int(m.group(1)): p for p in qdir.iterdir() if (m := _METADT_PROMPT.match(p.name))}
    tasks = [_task_of(fam, t, p) for t, p in sorted(found.items())]
    goals = Path(goals_file) if goals_file else find_goals_file(qdir / "dataset_task_0.pkl")
    check_goals(goals, fam, sorted({*tasks, *[_task_of(fam, t, p) for t, p in prompts.items()]}))
    _prepare(data_dir, fam)
    _pickle_warning(src)
    plan: Plan = [(t, quality, found[t], source_record(found[t], goals)) for t in tasks]
    plan += [(t, PROMPT, p, {**source_record(p, goals), "prompt_quality": quality}) for t, p in sorted(prompts.items())
             if _want_prompt(data_dir, fam, t, quality)]
    got = _read_all(plan, lambda p, t: read_metadt_pickle(p, t, fam.max_episode_steps), fam)
    return _finish(data_dir, fam, got, {"format": "metadt", "dir": str(src.absolute()), "quality": quality,
                                        "goals_file": str(goals.absolute())})


def _check_promptdt_tasks(tasks_dir: Path, env: str, fam: TaskFamily, tasks: list[int]) -> None:
    """Prompt-DT's ``config_<env>_task{i}.pkl`` files must give each task the family's parameters."""
    import pickle

    from lpdt.envs.tasks_file import TOLERANCE, _dict_params, same_params

    for t in tasks:
        f = tasks_dir / f"config_{env}_task{t}.pkl"
        if not f.is_file():
            raise DataError(f"no Prompt-DT task file {f.name} in {tasks_dir}; give Prompt-DT's config/{env} "
                            "folder (tasks_dir), or leave it out to skip the check")
        try:
            with open(f, "rb") as fh:
                data = pickle.load(fh)  # noqa: S301 - warned about by the importer
            theirs = _dict_params(fam, data[0] if isinstance(data, (list, tuple)) else data, str(f))
        except (OSError, pickle.UnpicklingError, EOFError, AttributeError, ImportError, IndexError) as e:
            raise DataError(f"cannot read Prompt-DT task file {f} ({e})") from None
        except ConfigError as e:
            raise DataError(str(e)) from None
        if not same_params(theirs, fam.task_params(t)):
            raise DataError(
                f"{f} gives task {t} the parameters {theirs}, but family {fam.name!r} has {fam.task_params(t)} "
                f"(tolerance {TOLERANCE}); build the family from a task file with Prompt-DT's tasks "
                "(family_tasks=...) and import again"
            )


def import_promptdt_dir(src: str | Path, data_dir: str | Path, fam: TaskFamily, quality: str = "expert",
                        env: str | None = None, tasks_dir: str | Path | None = None) -> dict[str, Any]:
    """Import Prompt-DT's per-task trajectory-list pickles of one quality from ``src`` (see module docstring)."""
    from lpdt.data.metadt_import import read_metadt_pickle

    _check_quality(quality)
    src = Path(src)
    if not src.is_dir():
        raise DataError(f"no folder {src}; give Prompt-DT's data/<env> folder")
    data = [(m, p) for p in sorted(src.iterdir()) if (m := _PDT_DATA.match(p.name)) and m["quality"] == quality]
    envs = sorted({m["env"] for m, _ in data})
    if env is not None:
        data = [(m, p) for m, p in data if m["env"] == env]
    elif len(envs) > 1:
        raise ConfigError(f"{src} holds Prompt-DT data of several environments ({', '.join(envs)}); choose one "
                          "with --env")
    if not data:
        raise DataError(f"no Prompt-DT {quality} data (<env>-<task>-{quality}.pkl) in {src}"
                        + (f" for --env {env}" if env else ""))
    env = data[0][0]["env"]
    found = {_task_of(fam, int(m["task"]), p): p for m, p in data}
    prompts = {_task_of(fam, int(m["task"]), p): p for p in sorted(src.iterdir())
               if (m := _PDT_PROMPT.match(p.name)) and m["env"] == env and m["quality"] == "expert"}
    tasks = sorted(found)
    _pickle_warning(src)
    if tasks_dir:
        _check_promptdt_tasks(Path(tasks_dir), env, fam, sorted({*tasks, *prompts}))
    else:
        warnings.warn(f"the task parameters of {src} were not checked against family {fam.name!r}; pass Prompt-DT's "
                      f"config/{env} folder (--tasks-dir) to check them", UserWarning, stacklevel=2)
    _prepare(data_dir, fam)

    def rec(p: Path) -> dict[str, Any]:
        from lpdt.utils import sha256_file

        return {"source": "promptdt_pickle", "source_file": p.name, "source_sha256": sha256_file(p)}

    plan: Plan = [(t, quality, found[t], rec(found[t])) for t in tasks]
    plan += [(t, PROMPT, p, rec(p)) for t, p in sorted(prompts.items()) if _want_prompt(data_dir, fam, t, quality)]
    got = _read_all(plan, lambda p, t: read_metadt_pickle(p, t, fam.max_episode_steps), fam)
    return _finish(data_dir, fam, got, {"format": "promptdt", "dir": str(src.absolute()), "env": env,
                                        "quality": quality, "tasks_checked": bool(tasks_dir)})


def import_npz_dir(src: str | Path, data_dir: str | Path, fam: TaskFamily, quality: str | None = None
                   ) -> dict[str, Any]:
    """Import an ``lpdt data export --format npz`` folder (``src`` or ``src/<slug>``); ``quality``: only that one."""
    from lpdt.data.export import export_record, read_npz
    from lpdt.data.layout import family_slug

    src = Path(src)
    if (src / family_slug(fam.name)).is_dir():
        src = src / family_slug(fam.name)
    files = sorted(src.glob("task-*.npz")) if src.is_dir() else []
    if not files:
        raise DataError(f"no exported files (task-<i>-<quality>.npz) in {src}; make them with "
                        "`lpdt data export DIR --format npz`")
    plan: Plan = []
    read: dict[Path, list[Episode]] = {}
    for f in files:
        t, q, read[f] = read_npz(f, fam)
        if quality is None or q in (quality, PROMPT):
            plan.append((t, q, f, export_record(f)))
    got = _read_all(plan, lambda p, t: read[p], fam)
    if not got:
        raise DataError(f"no {quality} files in {src}")
    _prepare(data_dir, fam)
    return _finish(data_dir, fam, got, {"format": "npz", "dir": str(src.absolute()), "quality": quality or "all"})


def import_dir(fmt: str, src: str | Path, data_dir: str | Path, fam: TaskFamily, quality: str | None = None,
               **options: Any) -> dict[str, Any]:
    """Dispatch on ``fmt`` (one of :data:`FORMATS`)."""
    if fmt == "metadt":
        return import_metadt_dir(src, data_dir, fam, quality or "expert", goals_file=options.get("goals_file"))
    if fmt == "promptdt":
        return import_promptdt_dir(src, data_dir, fam, quality or "expert", env=options.get("env"),
                                   tasks_dir=options.get("tasks_dir"))
    if fmt == "npz":
        return import_npz_dir(src, data_dir, fam, quality)
    raise ConfigError(f"unknown import format {fmt!r}; use one of {', '.join(FORMATS)}")
