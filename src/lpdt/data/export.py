"""``lpdt data export DIR --format npz``: plain arrays for tools that do not read Minari, and their reader.

Layout written under ``DIR``::

    <slug>/export.json               family description, splits, references, one entry per file
    <slug>/task-07-expert.npz        one file per (task, quality); quality "prompt" = the prompt set

Arrays of one ``.npz`` (N = steps summed over the episodes, in stored episode order)::

    observations       [N, obs_dim] float32   state at which each action was taken
    next_observations  [N, obs_dim] float32   state after the action
    actions            [N, act_dim] float32
    rewards            [N] float32
    terminals          [N] bool               the episode ended in a terminal state at this step
    timeouts           [N] bool               the episode was cut by the time limit at this step
    episode_lengths    [n_episodes] int64     cut the flat arrays into episodes with these
    seeds              [n_episodes] int64     env reset seed of each episode, -1 when unknown
    task_id            [] int64
    task_params        [] str                 JSON of the task's parameters, e.g. {"goal": [0.1, -0.4]}
    task_<name>        [] or [k] float64      the parameter itself, e.g. task_goal, task_velocity
    family, quality    [] str

A family's export is written in a temporary folder and renamed into place when complete.
:func:`read_npz` turns a file back into episodes (``lpdt data import npz``).
"""

from __future__ import annotations

import json
import time
import zipfile
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from lpdt.data.layout import PROMPT, QUALITIES, _code_version, _jsonable, family_slug
from lpdt.data.storage import Episode
from lpdt.errors import ConfigError, DataError
from lpdt.utils import sha256_file

if TYPE_CHECKING:
    from lpdt.envs.base import TaskFamily

#: fields of a dataset's lpdt record that a re-import recomputes (the rest travels in export.json)
_RECOMPUTED = ("family", "task_id", "task_params", "tasks_file", "quality", "n_episodes", "n_steps", "mean_return",
               "std_return", "sha256", "created", "code", "path")
FORMATS = ("npz",)
"""Export formats (``--format``)."""
INDEX_FILE = "export.json"


def npz_name(task_id: int, quality: str) -> str:
    """File name of one exported dataset: ``task-07-expert.npz``."""
    return f"task-{int(task_id):02d}-{quality}.npz"


def episodes_to_arrays(episodes: Sequence[Episode]) -> dict[str, np.ndarray]:
    """Flat step arrays of episodes (see module docstring for the keys and shapes)."""
    nxt = []
    for e in episodes:
        last = e.observations[-1] if e.last_observation is None else e.last_observation
        nxt.append(np.concatenate([e.observations[1:], np.asarray(last, np.float32).reshape(1, -1)]))  # [T, obs]
    lengths = np.asarray([len(e) for e in episodes], np.int64)
    ends = np.cumsum(lengths) - 1  # index of each episode's last step
    term, tout = np.zeros(int(lengths.sum()), bool), np.zeros(int(lengths.sum()), bool)
    for e, end in zip(episodes, ends, strict=True):
        (term if e.terminated else tout)[end] = True
    return {
        "observations": np.concatenate([e.observations for e in episodes]).astype(np.float32),
        "next_observations": np.concatenate(nxt).astype(np.float32),
        "actions": np.concatenate([e.actions for e in episodes]).astype(np.float32),
        "rewards": np.concatenate([e.rewards for e in episodes]).astype(np.float32),
        "terminals": term, "timeouts": tout, "episode_lengths": lengths,
        "seeds": np.asarray([-1 if e.seed is None else int(e.seed) for e in episodes], np.int64),
    }


def export_family(data_dir: str | Path, family_name: str, out_dir: str | Path, fmt: str = "npz",
                  qualities: Sequence[str] | None = None) -> Path:
    """Export every dataset of the family's manifest (optionally only ``qualities``) to ``out_dir/<slug>/``.

    Returns that folder. Task parameters come from the manifest (no env is built); datasets are
    read with checksum verification; an existing export of the family is replaced as a whole.
    """
    from lpdt.data.storage import load_episodes, read_manifest
    from lpdt.utils import atomic_dir

    if fmt not in FORMATS:
        raise ConfigError(f"unknown export format {fmt!r}; use one of {', '.join(FORMATS)}")
    manifest = read_manifest(data_dir, family_name)
    infos = sorted((manifest.get("datasets") or {}).values(), key=lambda i: (str(i["quality"]), int(i["task_id"])))
    if qualities:
        infos = [i for i in infos if i["quality"] in qualities]
    if not infos:
        raise DataError(f"nothing to export: family {family_name!r} in {data_dir} has no datasets"
                        + (f" of quality {', '.join(qualities)}" if qualities else ""))
    fam_rec = manifest.get("family") or {}
    all_params = fam_rec.get("task_params") or {}
    final = Path(out_dir).absolute() / family_slug(family_name)
    entries = []
    with atomic_dir(final) as tmp:
        for info in infos:
            t, q = int(info["task_id"]), str(info["quality"])
            eps = load_episodes(data_dir, family_name, q, [t])[t]
            arrays = episodes_to_arrays(eps)
            params = info.get("task_params") or all_params.get(str(t)) or {}
            for k, v in params.items():
                arrays[f"task_{k}"] = np.asarray(v, np.float64)
            arrays.update(task_id=np.asarray(t, np.int64), task_params=np.asarray(json.dumps(_jsonable(params))),
                          family=np.asarray(family_name), quality=np.asarray(q))
            path = tmp / npz_name(t, q)
            with open(path, "wb") as f:
                np.savez(f, **arrays)
            entries.append({"file": path.name, "task_id": t, "quality": q, "episodes": len(eps),
                            "steps": int(arrays["rewards"].shape[0]), "sha256": sha256_file(path),
                            "source_sha256": info["sha256"],
                            "record": {k: v for k, v in info.items() if k not in _RECOMPUTED}})
        index = {"format": "npz", "version": 1, "family": fam_rec, "references": manifest.get("references"),
                 "exported": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "code": dict(_code_version()),
                 "source": str(Path(data_dir).absolute()), "files": entries}
        (tmp / INDEX_FILE).write_text(json.dumps(_jsonable(index), indent=2, sort_keys=True) + "\n")
    return final


def read_npz(path: str | Path, family: TaskFamily) -> tuple[int, str, list[Episode]]:
    """``(task_id, quality, episodes)`` of one exported file; the file's task parameters must be the family's."""
    from lpdt.envs.tasks_file import TOLERANCE, same_params

    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            d = {k: z[k] for k in z.files}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as e:
        raise DataError(f"cannot read {path} ({type(e).__name__}: {e}); re-export it with "
                        "`lpdt data export DIR --format npz`") from None
    need = ("observations", "actions", "rewards", "terminals", "episode_lengths", "task_id", "quality")
    missing = [k for k in need if k not in d]
    if missing:
        raise DataError(f"{path} lacks the arrays {', '.join(missing)}; it is not an lpdt npz export "
                        "(`lpdt data export` writes them)")
    t, q = int(d["task_id"]), str(d["quality"])
    try:
        family.check_task(t)
    except ValueError as e:
        raise DataError(f"{path}: {e}") from None
    if q not in (*QUALITIES, PROMPT):
        raise DataError(f"{path} has quality {q!r}; lpdt knows {', '.join((*QUALITIES, PROMPT))}")
    if "task_params" in d:
        theirs = json.loads(str(d["task_params"]))
        if not same_params(theirs, family.task_params(t)):
            raise DataError(
                f"{path} was made for task {t} with parameters {theirs}, but family {family.name!r} has "
                f"{family.task_params(t)} (tolerance {TOLERANCE}); import with the family's task file of the "
                "export (family_tasks=...)"
            )
    lengths = np.asarray(d["episode_lengths"], np.int64)
    n = int(lengths.sum())
    if n != len(d["rewards"]) or lengths.min(initial=1) < 1:
        raise DataError(f"{path}: episode_lengths sum to {n} but there are {len(d['rewards'])} steps")
    nxt = d.get("next_observations")
    seeds = d.get("seeds", np.full(len(lengths), -1))
    starts = np.concatenate([[0], np.cumsum(lengths)[:-1]])
    eps = []
    for i, (s, n_i) in enumerate(zip(starts, lengths, strict=True)):
        sl = slice(int(s), int(s + n_i))
        eps.append(Episode(
            observations=np.asarray(d["observations"][sl], np.float32),
            actions=np.asarray(d["actions"][sl], np.float32),
            rewards=np.asarray(d["rewards"][sl], np.float32), task_id=t,
            last_observation=None if nxt is None else np.asarray(nxt[sl][-1], np.float32),
            terminated=bool(d["terminals"][sl][-1]),
            seed=None if int(seeds[i]) < 0 else int(seeds[i]),
        ))
    return t, q, eps


def export_record(path: str | Path) -> dict[str, Any]:
    """Provenance of a dataset imported from an npz file: the original dataset's record when ``export.json``
    beside it lists the file with this sha256 (checkpoints, seeds, fingerprint ...), plus the file itself."""
    path = Path(path)
    sha = sha256_file(path)
    rec: dict[str, Any] = {}
    try:
        index = json.loads((path.parent / INDEX_FILE).read_text())
        entry = next((e for e in index.get("files", []) if e.get("file") == path.name and e.get("sha256") == sha), {})
        rec = dict(entry.get("record") or {})
    except (OSError, ValueError, AttributeError, TypeError):
        pass  # no or unreadable index: the arrays alone
    original = {k: rec.pop(k) for k in ("source", "source_file", "source_sha256") if k in rec}
    rec.update(source="npz", source_file=path.name, source_sha256=sha)
    if original:
        rec["original_source"] = original
    return rec
