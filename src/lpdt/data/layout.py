"""Names and paths of the on-disk dataset layout, and small file helpers (see lpdt.data.storage)."""

from __future__ import annotations

import json
import os
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from lpdt.config import CollectConfig, to_dict
from lpdt.errors import ConfigError
from lpdt.utils import sha256_file  # noqa: F401  (the manifest's checksums; data.storage reads it from here too)

QUALITIES = ("medium", "expert", "mixed", "replay")
PROMPT = "prompt"
NAMESPACE = "lpdt"
DATA_FILE = "main_data.hdf5"
META_FILE = "metadata.json"
MANIFEST_FILE = "manifest.json"
TMP_PREFIX = ".tmp-write-"
_ENV_LOCK = threading.RLock()


# --------------------------------------------------------------------------- names and paths


def family_slug(family_name: str) -> str:
    """Folder-safe family name: ``"ml1/reach-v3"`` -> ``"ml1-reach-v3"``."""
    return family_name.replace("/", "-")


def _check_quality(quality: str) -> None:
    if quality not in QUALITIES + (PROMPT,):
        raise ConfigError(f"unknown dataset quality {quality!r}; use one of {', '.join(QUALITIES + (PROMPT,))}")


def dataset_id(family_name: str, task_id: int, quality: str) -> str:
    """Minari id of one dataset, e.g. ``"lpdt/point_robot/task-07-expert-v0"`` (``prompt``: prompt set)."""
    _check_quality(quality)
    return f"{NAMESPACE}/{family_slug(family_name)}/task-{int(task_id):02d}-{quality}-v0"


def family_dir(data_dir: str | Path, family_name: str) -> Path:
    """``data_dir/<slug>``: everything collected for one family."""
    return Path(data_dir).absolute() / family_slug(family_name)


def minari_root(data_dir: str | Path, family_name: str) -> Path:
    """``data_dir/<slug>/minari``: the value for ``MINARI_DATASETS_PATH``."""
    return family_dir(data_dir, family_name) / "minari"


def dataset_path(data_dir: str | Path, family_name: str, task_id: int, quality: str) -> Path:
    """Folder of one dataset (holds ``data/main_data.hdf5`` and ``data/metadata.json``)."""
    return minari_root(data_dir, family_name) / dataset_id(family_name, task_id, quality)


def collect_command(family_name: str, data_dir: str | Path = "data", quality: str | None = None) -> str:
    """The command that makes a family's datasets (quoted in error messages): where its manifest records how
    they were collected, with those settings (:func:`recorded_collect_overrides`), so that it re-makes deleted
    datasets beside the others instead of failing on "collected with other settings"."""
    cmd = f"lpdt collect family={family_name}"
    if str(data_dir) not in ("data", "data/"):
        cmd += f" data_dir={data_dir}"
    recorded = recorded_collect_overrides(data_dir, family_name)
    cmd += "".join(f" {_shell_word(o)}" for o in recorded)
    if quality == "replay" and not any(o.startswith("collect.qualities=") for o in recorded):
        cmd += " 'collect.qualities=[medium,expert,mixed,replay]'"
    return cmd


RECOLLECT_SKIP = ("workers", "executor", "max_envs", "references", "ray_address")
"""Collect settings a re-collection need not repeat: how the work ran (processes, Ray, envs open at once), not what
it made."""


def recorded_collect_overrides(data_dir: str | Path, family_name: str) -> list[str]:
    """``collect.KEY=VALUE`` for every collect setting a family's manifest records away from its default (and
    ``family_tasks=`` for a task file), i.e. what ``lpdt collect`` needs to make the same data again; [] where the
    manifest is missing or unreadable."""
    try:
        m = json.loads((family_dir(data_dir, family_name) / MANIFEST_FILE).read_text())
        recorded = m["collect"]
    except (OSError, ValueError, KeyError, TypeError):
        return []
    if not isinstance(recorded, dict):
        return []
    default = to_dict(CollectConfig())
    out = [f"collect.{k}={_value(v)}" for k, v in recorded.items()
           if k in default and k not in RECOLLECT_SKIP and _value(v) != _value(default[k])]
    tasks_file = (m.get("family") or {}).get("tasks_file") if isinstance(m.get("family"), dict) else None
    if isinstance(tasks_file, dict) and tasks_file.get("path"):
        out.insert(0, f"family_tasks={tasks_file['path']}")
    return out


def _value(v: Any) -> str:
    if isinstance(v, (list, tuple)):
        return "[" + ",".join(_value(x) for x in v) + "]"
    if v is None:
        return "null"
    return str(v).lower() if isinstance(v, bool) else str(v)


def _shell_word(o: str) -> str:
    """``o`` quoted where a shell would change it (brackets glob, spaces split)."""
    return f"'{o}'" if any(ch in o for ch in "[]* ?{}") else o


@contextmanager
def minari_datasets_path(path: str | Path) -> Iterator[Path]:
    """Set ``MINARI_DATASETS_PATH`` for the duration of the block (Minari reads it per call)."""
    with _ENV_LOCK:
        old = os.environ.get("MINARI_DATASETS_PATH")
        os.environ["MINARI_DATASETS_PATH"] = str(path)
        try:
            yield Path(path)
        finally:
            if old is None:
                os.environ.pop("MINARI_DATASETS_PATH", None)
            else:
                os.environ["MINARI_DATASETS_PATH"] = old


@lru_cache(maxsize=1)
def _code_version() -> dict[str, str]:
    from lpdt.utils import code_version

    return code_version()


def _jsonable(obj: Any) -> Any:
    """Plain JSON types (numpy scalars/arrays, tuples, paths converted)."""

    def conv(x: Any) -> Any:
        if isinstance(x, np.ndarray):
            return x.tolist()
        if isinstance(x, np.generic):
            return x.item()
        if isinstance(x, Path):
            return str(x)
        raise TypeError(f"not JSON-serialisable: {type(x).__name__}")

    return json.loads(json.dumps(obj, default=conv))
