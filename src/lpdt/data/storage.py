"""The dataset contract: one Minari dataset per (family, task, quality), plus a manifest (docs/design.md, §4).

On-disk layout under ``data_dir``::

    <slug>/                                   slug = family name with "/" -> "-"
      manifest.json                           authoritative record (see write_manifest)
      minari/                                 value for MINARI_DATASETS_PATH
        lpdt/namespace_metadata.json
        lpdt/<slug>/namespace_metadata.json
        lpdt/<slug>/task-07-expert-v0/data/{main_data.hdf5, metadata.json}
      sac/task-07.safetensors                 SAC actor checkpoints (lpdt.collect)

Every dataset loads with plain ``minari.load_dataset("lpdt/<slug>/task-07-expert-v0")``
(with ``MINARI_DATASETS_PATH=<slug>/minari``), and ``recover_environment()`` rebuilds the
task's env (its EnvSpec carries ``task_id``). Our own record sits under the ``"lpdt"`` key
of Minari's ``metadata.json`` (task parameters, quality, checkpoint, seeds, sha256 of the
data file); the manifest gathers these for the whole family.

Writes are atomic: a dataset is built in a temporary folder beside ``minari/`` and renamed
into place only when complete, so a reader never sees a half-written dataset.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import tempfile
import time
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from lpdt.data.layout import (  # noqa: F401  (re-exported: the storage API)
    DATA_FILE,
    MANIFEST_FILE,
    META_FILE,
    NAMESPACE,
    PROMPT,
    QUALITIES,
    TMP_PREFIX,
    _check_quality,
    _code_version,
    _jsonable,
    collect_command,
    dataset_id,
    dataset_path,
    family_dir,
    family_slug,
    minari_datasets_path,
    minari_root,
)
from lpdt.errors import ConfigError, DataError
from lpdt.utils import sha256_file

if TYPE_CHECKING:
    from lpdt.envs.base import TaskFamily



@dataclass
class Episode:
    """One episode of one task, as arrays."""

    observations: np.ndarray  # [T, obs_dim] float32: the state at which each action was taken
    actions: np.ndarray  # [T, act_dim] float32
    rewards: np.ndarray  # [T] float32
    task_id: int
    last_observation: np.ndarray | None = None
    """[obs_dim]: the state after the last action (Minari's final observation); None when
    unknown (then the last observation is repeated on disk)."""
    terminated: bool = False
    """True when the episode ended in a terminal state (False: cut by the time limit)."""
    seed: int | None = None
    """The env reset seed of this episode, when known."""
    success: bool | None = None
    """Whether the env reported ``info["success"]`` at any step (Meta-World); None where it reports none.
    A dataset stores the rate over its episodes in its metadata (``success_rate``)."""

    def __len__(self) -> int:
        return int(self.rewards.shape[0])

    @property
    def ret(self) -> float:
        """Undiscounted return."""
        return float(np.sum(self.rewards, dtype=np.float64))


# --------------------------------------------------------------------------- writing


def _as_family(family: TaskFamily | str) -> TaskFamily:
    if isinstance(family, str):
        from lpdt.envs import get_family

        return get_family(family)
    return family


def _buffers(episodes: Sequence[Episode], fam: TaskFamily, task_id: int) -> list[Any]:
    """Validate episodes and turn them into Minari EpisodeBuffers (T+1 observations)."""
    from minari.data_collector import EpisodeBuffer

    out = []
    for i, ep in enumerate(episodes):
        obs = np.asarray(ep.observations, np.float32)
        act = np.asarray(ep.actions, np.float32)
        rew = np.asarray(ep.rewards, np.float32).reshape(-1)
        n = rew.shape[0]
        if n == 0 or obs.shape != (n, fam.obs_dim) or act.shape != (n, fam.act_dim):
            raise DataError(
                f"episode {i} of task {task_id} has observations {obs.shape}, actions {act.shape}, rewards "
                f"{rew.shape}; family {fam.name!r} needs [T, {fam.obs_dim}], [T, {fam.act_dim}], [T] with T >= 1"
            )
        if int(ep.task_id) != int(task_id):
            raise DataError(f"episode {i} belongs to task {ep.task_id}, not to task {task_id}")
        last = obs[-1] if ep.last_observation is None else np.asarray(ep.last_observation, np.float32)
        term = np.zeros(n, dtype=bool)
        trunc = np.zeros(n, dtype=bool)
        term[-1], trunc[-1] = bool(ep.terminated), not bool(ep.terminated)
        out.append(
            EpisodeBuffer(
                id=i,
                seed=None if ep.seed is None else int(ep.seed),
                observations=np.concatenate([obs, last.reshape(1, -1)], axis=0),  # [T+1, obs_dim]
                actions=act,
                rewards=rew,
                terminations=term,
                truncations=trunc,
            )
        )
    return out


def write_task_dataset(
    data_dir: str | Path,
    family: TaskFamily | str,
    task_id: int,
    quality: str,
    episodes: Sequence[Episode],
    extra_metadata: dict[str, Any] | None = None,
) -> Path:
    """Write one Minari dataset atomically (replacing an existing one); returns its folder.

    ``extra_metadata`` (JSON-serialisable: checkpoint step/score, seeds, ...) is stored
    under the ``"lpdt"`` key of Minari's metadata next to the task parameters, quality,
    episode count, mean return and the sha256 of the data file.
    """
    import minari

    from lpdt.utils import atomic_write_json

    fam = _as_family(family)
    fam.check_task(task_id)
    ds_id = dataset_id(fam.name, task_id, quality)
    if not episodes:
        raise DataError(f"no episodes given for {ds_id}")
    buffers = _buffers(episodes, fam, task_id)
    returns = [ep.ret for ep in episodes]
    fdir = family_dir(data_dir, fam.name)
    fdir.mkdir(parents=True, exist_ok=True)
    tmp_root = Path(tempfile.mkdtemp(dir=fdir, prefix=TMP_PREFIX))
    try:
        version = dict(_code_version())
        with minari_datasets_path(tmp_root), warnings.catch_warnings():
            warnings.filterwarnings("ignore", message=r"`(author_email|eval_env)` is set to None")
            env = fam.make_env(task_id)
            try:
                ds = minari.create_dataset_from_buffers(
                    dataset_id=ds_id,
                    buffer=buffers,
                    env=env,
                    algorithm_name="SAC" if quality != "replay" else "SAC (training episodes)",
                    author="lpdt",
                    code_permalink=f"lpdt {version.get('lpdt')} git {version.get('git_commit', 'unknown')}",
                    description=(
                        f"{fam.name} task {task_id} {fam.task_params(task_id)}: {quality} data, "
                        f"{len(buffers)} episodes (lpdt)"
                    ),
                )
            finally:
                env.close()
            built = tmp_root / ds_id
            info = dict(_jsonable(extra_metadata or {}))
            info.update(
                {
                    "family": fam.name,
                    "task_id": int(task_id),
                    "task_params": fam.task_params(task_id),
                    "tasks_file": fam.tasks_source(),
                    "quality": quality,
                    "n_episodes": len(buffers),
                    "n_steps": int(sum(len(b.rewards) for b in buffers)),
                    "mean_return": float(np.mean(returns)),
                    "std_return": float(np.std(returns)),
                    "max_return": float(np.max(returns)),
                    **({"success_rate": float(np.mean([bool(e.success) for e in episodes]))}
                       if all(e.success is not None for e in episodes) else {}),
                    "sha256": sha256_file(built / "data" / DATA_FILE),
                    "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
                    "code": version,
                }
            )
            ds.storage.update_metadata({"lpdt": _jsonable(info)})
        final = dataset_path(data_dir, fam.name, task_id, quality)
        root = minari_root(data_dir, fam.name)
        for ns in (NAMESPACE, f"{NAMESPACE}/{family_slug(fam.name)}"):
            ns_file = root / ns / "namespace_metadata.json"
            if not ns_file.exists():
                atomic_write_json(ns_file, {"description": f"lpdt datasets ({ns})"})
        if final.exists():
            os.replace(final, tmp_root / "replaced")
        os.replace(built, final)
        return final
    finally:
        shutil.rmtree(tmp_root, ignore_errors=True)


# --------------------------------------------------------------------------- reading


def _corrupt(ds_id: str, path: Path, why: str, family_name: str, data_dir: str | Path) -> DataError:
    return DataError(
        f"dataset {ds_id} is corrupt ({why}); delete the folder {path} and re-collect with "
        f"`{collect_command(family_name, data_dir)}`"
    )


def dataset_info(data_dir: str | Path, family_name: str, task_id: int, quality: str) -> dict[str, Any] | None:
    """The ``"lpdt"`` record of one dataset, or None when the dataset does not exist."""
    path = dataset_path(data_dir, family_name, task_id, quality)
    meta_file = path / "data" / META_FILE
    if not meta_file.is_file():
        return None
    ds_id = dataset_id(family_name, task_id, quality)
    try:
        info = json.loads(meta_file.read_text())["lpdt"]
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise _corrupt(ds_id, path, f"unreadable {META_FILE}: {e}", family_name, data_dir) from None
    if not isinstance(info, dict) or "sha256" not in info:
        raise _corrupt(ds_id, path, f"{META_FILE} has no lpdt record", family_name, data_dir)
    if not (path / "data" / DATA_FILE).is_file():  # e.g. a copy that kept the metadata only
        raise _corrupt(ds_id, path, f"{DATA_FILE} is missing", family_name, data_dir)
    return info


def _read_episodes(file: Path, task_id: int, n: int) -> list[Episode]:
    """The first ``n`` episodes of a Minari HDF5 file: one low-level read per array (fast)."""
    import h5py

    def read(fid: Any, name: str) -> np.ndarray:
        d = h5py.h5d.open(fid, name.encode())
        arr = np.empty(d.shape, dtype=d.dtype)
        d.read(h5py.h5s.ALL, h5py.h5s.ALL, arr)
        return arr

    out = []
    with h5py.File(file, "r") as f:
        fid = f.id
        for i in range(n):
            g = f"episode_{i}"
            obs = read(fid, f"{g}/observations").astype(np.float32, copy=False)  # [T+1, obs_dim]
            term = read(fid, f"{g}/terminations")
            seed = None
            if h5py.h5a.exists(fid, b"seed", obj_name=g.encode()):
                attr = h5py.h5a.open(fid, b"seed", obj_name=g.encode())
                val = np.empty(attr.shape, dtype=attr.dtype)
                attr.read(val)
                seed = int(val)
            out.append(
                Episode(
                    observations=obs[:-1],
                    actions=read(fid, f"{g}/actions").astype(np.float32, copy=False),
                    rewards=read(fid, f"{g}/rewards").astype(np.float32, copy=False),
                    task_id=int(task_id),
                    last_observation=obs[-1],
                    terminated=bool(term[-1]) if len(term) else False,
                    seed=seed,
                )
            )
    return out


def ratio_count(n_episodes: int, ratio: float) -> int:
    """Episodes kept by a ratio subset: ``max(1, round(n * ratio))`` (half rounds up), at most n.

    Subsets are prefixes of the stored order, so a smaller ratio is nested in a larger one.
    """
    if isinstance(ratio, bool) or not isinstance(ratio, (int, float)) or not 0.0 < float(ratio) <= 1.0:
        raise ConfigError(f"data ratio must be in (0, 1] (e.g. 1.0, 0.5, 0.1, 0.05, 0.01), got {ratio!r}")
    return min(int(n_episodes), max(1, int(np.floor(n_episodes * float(ratio) + 0.5))))


def _other_tasks_error(where: str, fam: TaskFamily, task: int, recorded: Any, source: Any,
                       data_dir: str | Path) -> DataError:
    """The error for data collected with other task parameters than the family now has."""
    if isinstance(source, dict) and source.get("path"):
        was = f"family_tasks={source['path']}"
    elif source is None:
        was = "the family's seeded tasks: family_tasks=''"
    else:
        was = "its task file is not recorded"
    return DataError(
        f"{where} was collected for other task parameters than family {fam.name!r} now has (task {task}: data "
        f"{recorded}, family {fam.task_params(task)}); use the task file of the collection ({was}), or re-collect "
        f"into another data_dir with `{collect_command(fam.name, data_dir)}`"
    )


def check_task_params(data_dir: str | Path, family: TaskFamily, tasks: Sequence[int] | None = None) -> None:
    """Compare the manifest's task parameters (when a manifest exists) with ``family``'s; a mismatch is a DataError.

    Tolerance 1e-6 per number. Datasets without a manifest are checked one by one in
    :func:`load_episodes`.
    """
    from lpdt.envs.tasks_file import first_mismatch

    path = family_dir(data_dir, family.name) / MANIFEST_FILE
    if not path.is_file():
        return
    manifest = read_manifest(data_dir, family.name)
    fam_rec = manifest.get("family") or {}
    bad = first_mismatch(fam_rec.get("task_params") or {}, family, None if tasks is None else list(tasks))
    if bad is not None:
        raise _other_tasks_error(f"the data in {path.parent}", family, bad[0], bad[1], fam_rec.get("tasks_file"),
                                 data_dir)


def load_episodes(
    data_dir: str | Path,
    family: TaskFamily | str,
    quality: str,
    tasks: Sequence[int],
    ratio: float = 1.0,
    verify: bool = True,
) -> dict[int, list[Episode]]:
    """Episodes of ``quality`` for each task: ``{task_id: [Episode, ...]}`` (a ratio prefix).

    A missing dataset raises :class:`DataError` with the command that makes it; a corrupt one
    (sha256 mismatch with its record, unreadable HDF5) says to delete it and re-collect.
    ``verify=False`` skips the checksum. Given a family object (not only its name), each
    dataset's recorded task parameters must match the family's (else a DataError).
    """
    from lpdt.envs.tasks_file import same_params

    fam = None if isinstance(family, str) else family
    family_name = family if isinstance(family, str) else family.name
    _check_quality(quality)
    ratio_count(1, ratio)  # validate before reading
    out: dict[int, list[Episode]] = {}
    for t in tasks:
        t = int(t)
        ds_id = dataset_id(family_name, t, quality)
        path = dataset_path(data_dir, family_name, t, quality)
        info = dataset_info(data_dir, family_name, t, quality)
        if info is None:
            raise DataError(
                f"no {quality} dataset for task {t} of family {family_name!r} (looked for {path}); "
                f"make it with `{collect_command(family_name, data_dir, quality)}`"
            )
        if fam is not None and "task_params" in info and not same_params(info["task_params"], fam.task_params(t)):
            raise _other_tasks_error(f"dataset {ds_id}", fam, t, info["task_params"], info.get("tasks_file", "?"),
                                     data_dir)
        file = path / "data" / DATA_FILE
        if not file.is_file():
            raise _corrupt(ds_id, path, f"{DATA_FILE} is missing", family_name, data_dir)
        if verify and sha256_file(file) != info["sha256"]:
            raise _corrupt(ds_id, path, "checksum mismatch", family_name, data_dir)
        n = ratio_count(int(info["n_episodes"]), ratio)
        try:
            out[t] = _read_episodes(file, t, n)
        except (OSError, KeyError, ValueError, RuntimeError) as e:
            raise _corrupt(ds_id, path, f"unreadable HDF5: {e}", family_name, data_dir) from None
    return out


def load_prompts(data_dir: str | Path, family: TaskFamily | str, tasks: Sequence[int]) -> dict[int, list[Episode]]:
    """The prompt sets (expert episodes kept apart from training data) of ``tasks`` (see :func:`load_episodes`)."""
    return load_episodes(data_dir, family, PROMPT, tasks)


def episodes_digest(*sets: Mapping[int, Sequence[Episode]]) -> str:
    """sha256 (hex) of the episodes a run trains on, float for float: task ids, and each episode's observations,
    actions, rewards, final observation and end flag, in task and episode order, for each set in turn.

    Two collections from one preset agree bit for bit only on one CPU type (the Reach data collected again on
    an Intel VM chose other SAC checkpoints on 9 of 20 goals than the AMD collection), and a data folder can be
    collected again after a run trained on it. So a run records this digest of what it loaded
    (``RunInfo.data_digests``), and ``lpdt report`` says when runs compared side by side learnt from different
    data. The order of the mapping's keys does not matter (tasks are sorted).
    """
    h = hashlib.sha256()
    for episodes in sets:
        h.update(b"set")
        for t in sorted(int(k) for k in episodes):
            eps = episodes[t]
            h.update(f"task {t} {len(eps)}".encode())
            for e in eps:
                for name, arr in (("o", e.observations), ("a", e.actions), ("r", e.rewards),
                                  ("l", e.last_observation)):
                    if arr is None:
                        h.update(f"{name}-".encode())
                        continue
                    a = np.ascontiguousarray(arr, dtype="<f4")  # as the sampler reads them
                    h.update(f"{name}{a.shape}".encode())
                    h.update(a.tobytes())
                h.update(b"T" if e.terminated else b"F")
    return h.hexdigest()


# --------------------------------------------------------------------------- manifest


def _scan(data_dir: str | Path, family_name: str) -> dict[str, dict[str, Any]]:
    """Every complete dataset of the family: ``{dataset_id: lpdt record (+ relative path)}``."""
    base = minari_root(data_dir, family_name) / NAMESPACE / family_slug(family_name)
    found: dict[str, dict[str, Any]] = {}
    if not base.is_dir():
        return found
    for d in sorted(p for p in base.iterdir() if p.is_dir()):
        meta = d / "data" / META_FILE
        if not meta.is_file():
            continue
        try:
            info = json.loads(meta.read_text())["lpdt"]
            ds_id = dataset_id(family_name, int(info["task_id"]), info["quality"])
        except (OSError, ValueError, KeyError, TypeError) as e:
            raise _corrupt(d.name, d, f"unreadable {META_FILE}: {e}", family_name, data_dir) from None
        rel = (d / "data" / DATA_FILE).relative_to(family_dir(data_dir, family_name))
        found[ds_id] = {**info, "path": str(rel)}
    return found


def write_manifest(
    data_dir: str | Path,
    family: TaskFamily | str,
    collect_config: dict[str, Any],
    extra: dict[str, Any] | None = None,
) -> Path:
    """(Re)write ``<slug>/manifest.json`` atomically from the datasets on disk.

    Holds the family description (task parameters), splits, the collection config, code
    version, creation time and, per dataset: sha256 of the data file (re-hashed now and
    checked against the dataset's own record), episodes, steps, mean return, checkpoint.
    The previous manifest's ``"references"`` (:mod:`lpdt.data.references`) are kept unless
    ``extra`` gives new ones; stale numbers are recomputed when read.
    """
    from lpdt.utils import atomic_write_json

    fam = _as_family(family)
    datasets = _scan(data_dir, fam.name)
    fdir = family_dir(data_dir, fam.name)
    kept = {}
    if (fdir / MANIFEST_FILE).is_file():
        try:
            old = json.loads((fdir / MANIFEST_FILE).read_text())
            if isinstance(old, dict) and isinstance(old.get("references"), dict):
                kept["references"] = old["references"]
        except (OSError, ValueError):
            pass  # an unreadable old manifest is replaced; its references are recomputed when asked for
    bad = [(ds_id, (fdir / info["path"]).parent.parent) for ds_id, info in datasets.items()
           if sha256_file(fdir / info["path"]) != info["sha256"]]
    if len(bad) == 1:
        raise _corrupt(bad[0][0], bad[0][1], "checksum mismatch", fam.name, data_dir)
    if bad:  # every one of them, not the first: one deletion and one re-collection mends them all
        raise DataError(f"{len(bad)} datasets of family {fam.name!r} are corrupt (checksum mismatch): "
                        f"{', '.join(d for d, _ in bad)}; delete their folders ({' '.join(str(p) for _, p in bad)}) "
                        f"and re-collect with `{collect_command(fam.name, data_dir)}`")
    manifest = {
        "format": 1,
        "family": fam.describe(),
        "splits": {"train": list(fam.train_tasks), "test": list(fam.test_tasks)},
        "collect": collect_config,
        "code": dict(_code_version()),
        "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "datasets": datasets,
        **kept,
        **(extra or {}),
    }
    path = fdir / MANIFEST_FILE
    atomic_write_json(path, _jsonable(manifest))
    return path


def read_manifest(data_dir: str | Path, family_name: str) -> dict[str, Any]:
    """The family's manifest; missing or unreadable -> :class:`DataError` with the fix."""
    path = family_dir(data_dir, family_name) / MANIFEST_FILE
    if not path.is_file():
        raise DataError(
            f"no manifest for family {family_name!r} at {path}; collect the data with "
            f"`{collect_command(family_name, data_dir)}`"
        )
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError) as e:
        raise DataError(
            f"manifest {path} is unreadable ({e}); delete it and re-run `{collect_command(family_name, data_dir)}` "
            "(finished tasks are skipped, the manifest is rebuilt)"
        ) from None


def checksum_problems(data_dir: str | Path, family_name: str) -> list[tuple[str, str]]:
    """``[(dataset_id, "missing" | "checksum mismatch"), ...]`` for the datasets listed in the manifest."""
    manifest = read_manifest(data_dir, family_name)
    fdir = family_dir(data_dir, family_name)
    bad = []
    for ds_id, info in manifest.get("datasets", {}).items():
        file = fdir / info["path"]
        if not file.is_file():
            bad.append((ds_id, "missing"))
        elif sha256_file(file) != info["sha256"]:
            bad.append((ds_id, "checksum mismatch"))
    return bad


def verify_checksums(data_dir: str | Path, family_name: str) -> None:
    """Re-hash every dataset listed in the manifest; any mismatch or missing file -> DataError."""
    bad = [f"{ds_id} ({why})" for ds_id, why in checksum_problems(data_dir, family_name)]
    if bad:
        raise DataError(
            f"{len(bad)} dataset(s) of family {family_name!r} fail verification: {', '.join(bad)}; delete "
            f"those folders under {minari_root(data_dir, family_name)} and re-collect with "
            f"`{collect_command(family_name, data_dir)}`"
        )
