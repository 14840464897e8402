"""Import Meta-DT's pickled datasets into lpdt's Minari storage (DESIGN §3).

Meta-DT stores each (task, quality) as a pickle of either a list of trajectory dicts
(``observations``, ``actions``, ``rewards`` and optionally ``next_observations``,
``terminals``/``dones``) or one dict of such arrays — flat ``[N, dim]`` arrays cut into
episodes at ``terminals``/``dones``/``timeouts`` (or every ``max_episode_steps`` steps), or
``[n_episodes, T, dim]`` arrays. Unpickling runs arbitrary code: only import files you trust.
"""

from __future__ import annotations

import pickle
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from lpdt.data.storage import Episode, _as_family, sha256_file, write_task_dataset
from lpdt.errors import DataError

_DONE_KEYS = ("terminals", "dones", "timeouts")


def _episode(d: dict[str, Any], task_id: int, where: str) -> Episode:
    try:
        obs = np.asarray(d["observations"], np.float32)
        act = np.asarray(d["actions"], np.float32)
        rew = np.asarray(d["rewards"], np.float32).reshape(-1)
    except KeyError as e:
        raise DataError(f"{where} lacks the array {e.args[0]!r} (needs observations, actions, rewards)") from None
    last = None
    if "next_observations" in d:
        last = np.asarray(d["next_observations"], np.float32)[-1]
    term = bool(np.asarray(d["terminals"]).reshape(-1)[-1]) if "terminals" in d and len(rew) else False
    return Episode(obs, act, rew, int(task_id), last_observation=last, terminated=term)


def _split_flat(d: dict[str, Any], task_id: int, max_steps: int) -> list[Episode]:
    """Cut flat ``[N, ...]`` arrays into episodes."""
    n = len(np.asarray(d["rewards"]).reshape(-1))
    ends = np.zeros(n, bool)
    for k in _DONE_KEYS:
        if k in d:
            ends |= np.asarray(d[k]).reshape(-1).astype(bool)
    if not ends.any():
        ends[max_steps - 1 :: max_steps] = True
    ends[-1] = True
    out, start = [], 0
    for end in np.nonzero(ends)[0]:
        part = {k: np.asarray(v)[start : end + 1] for k, v in d.items()
                if isinstance(v, (np.ndarray, list)) and len(v) == n}
        out.append(_episode(part, task_id, f"steps {start}..{end}"))
        start = end + 1
    return out


def read_metadt_pickle(path: str | Path, task_id: int, max_episode_steps: int) -> list[Episode]:
    """Episodes from a Meta-DT pickle (warns: unpickling executes code)."""
    warnings.warn(
        f"loading {path} with pickle: unpickling can execute arbitrary code; only import files you trust",
        UserWarning,
        stacklevel=2,
    )
    try:
        with open(path, "rb") as f:
            data = pickle.load(f)  # noqa: S301 - the documented, warned-about purpose of this function
    except (OSError, pickle.UnpicklingError, EOFError, AttributeError, ImportError) as e:
        raise DataError(f"cannot read Meta-DT pickle {path}: {e}") from None
    if isinstance(data, dict):
        obs = np.asarray(data.get("observations"))
        if obs.ndim == 3:  # [n_episodes, T, obs_dim]
            return [_episode({k: np.asarray(v)[i] for k, v in data.items()}, task_id, f"episode {i}")
                    for i in range(obs.shape[0])]
        return _split_flat(data, task_id, max_episode_steps)
    if isinstance(data, (list, tuple)) and all(isinstance(x, dict) for x in data):
        return [_episode(x, task_id, f"trajectory {i}") for i, x in enumerate(data)]
    raise DataError(f"{path}: expected a list of trajectory dicts or a dict of arrays, got {type(data).__name__}")


def import_metadt_pickle(
    path: str | Path, data_dir: str | Path, family: Any, task_id: int, quality: str
) -> Path:
    """Convert one Meta-DT pickle into the Minari dataset of (family, task, quality); returns its folder."""
    fam = _as_family(family)
    episodes = read_metadt_pickle(path, task_id, fam.max_episode_steps)
    extra = {"source": "metadt_pickle", "source_file": str(Path(path).name), "source_sha256": sha256_file(path)}
    return write_task_dataset(data_dir, fam, task_id, quality, episodes, extra)
