"""Import Meta-DT's pickled datasets into lpdt's Minari storage (docs/design.md, §4).

Meta-DT stores each (task, quality) as a pickle of either a list of trajectory dicts
(``dataset_task_prompt{i}.pkl``: ``observations``, ``actions``, ``rewards`` and optionally
``next_observations``, ``terminals``/``dones``) or one (Ordered)dict of such arrays
(``dataset_task_{i}.pkl``) — flat ``[N, dim]`` arrays cut into episodes at
``terminals``/``dones``/``timeouts`` (or every ``max_episode_steps`` steps), or
``[n_episodes, T, dim]`` arrays. Some files (cheetah_dir medium) name the arrays ``states``,
``next_states`` and ``dones``; both spellings are read. Where a ``masks`` array is present
(Meta-DT: 0 only at a true terminal), an episode counts as terminated only when its last
step is done with mask 0 (the time limit is a truncation).

Meta-DT's tasks come from its own files (``task_goals.npy`` / ``task_goals.pkl`` /
``task_info.json``), not from lpdt's seeds: an import reads the goal of its task from such
a file and refuses a goal that differs from the family's (collect/train with
``family_tasks=<that file>`` so that lpdt uses Meta-DT's tasks). Unpickling runs arbitrary
code: only import files you trust.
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
#: Meta-DT's alternative array names -> ours
_ALIASES = {"states": "observations", "next_states": "next_observations", "dones": "terminals"}
#: task files looked for beside a dataset pickle, then in its parent folder (Meta-DT's layout:
#: ``datasets/<Env>/task_goals.*`` and ``datasets/<Env>/<quality>/task_info.json``)
GOALS_FILES = ("task_info.json", "task_goals.npy", "task_goals.pkl")


def _normalise(d: dict[str, Any]) -> dict[str, Any]:
    """The dict with Meta-DT's alternative names (states, next_states, dones) also under ours."""
    out = dict(d)
    for alt, ours in _ALIASES.items():
        if alt in out and ours not in out:
            out[ours] = out[alt]
    return out


def _episode(d: dict[str, Any], task_id: int, where: str) -> Episode:
    d = _normalise(d)
    try:
        obs = np.asarray(d["observations"], np.float32)
        act = np.asarray(d["actions"], np.float32)
        rew = np.asarray(d["rewards"], np.float32).reshape(-1)
    except KeyError as e:
        raise DataError(f"{where} lacks the array {e.args[0]!r} (needs observations or states, actions, "
                        "rewards)") from None
    last = None
    if "next_observations" in d:
        last = np.asarray(d["next_observations"], np.float32)[-1]
    term = bool(np.asarray(d["terminals"]).reshape(-1)[-1]) if "terminals" in d and len(rew) else False
    if term and "masks" in d:  # Meta-DT: done at the time limit has mask 1 (not a terminal state)
        term = not bool(np.asarray(d["masks"]).reshape(-1)[-1])
    return Episode(obs, act, rew, int(task_id), last_observation=last, terminated=term)


def _split_flat(d: dict[str, Any], task_id: int, max_steps: int) -> list[Episode]:
    """Cut flat ``[N, ...]`` arrays into episodes."""
    d = _normalise(d)
    if "rewards" not in d:
        raise DataError(f"flat Meta-DT arrays lack 'rewards' (keys: {sorted(d)})")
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
    except (OSError, pickle.UnpicklingError, EOFError, AttributeError, ImportError, ValueError, TypeError) as e:
        raise DataError(f"cannot read the pickle {path} ({type(e).__name__}: {e}); is the file complete?") from None
    if isinstance(data, dict):
        data = _normalise(data)
        obs = np.asarray(data.get("observations"))
        if obs.ndim == 3:  # [n_episodes, T, obs_dim]
            return [_episode({k: np.asarray(v)[i] for k, v in data.items()}, task_id, f"episode {i}")
                    for i in range(obs.shape[0])]
        return _split_flat(data, task_id, max_episode_steps)
    if isinstance(data, (list, tuple)) and all(isinstance(x, dict) for x in data):
        return [_episode(x, task_id, f"trajectory {i}") for i, x in enumerate(data)]
    raise DataError(f"{path}: expected a list of trajectory dicts or a dict of arrays, got {type(data).__name__}")


def find_goals_file(path: str | Path) -> Path:
    """Meta-DT's task file for a dataset pickle: one of :data:`GOALS_FILES` beside it, else in its parent."""
    here = Path(path).absolute().parent
    for folder in (here, here.parent):
        for name in GOALS_FILES:
            if (folder / name).is_file():
                return folder / name
    raise DataError(
        f"no Meta-DT task file ({', '.join(GOALS_FILES)}) beside {path} or in {here.parent}; pass the file of "
        "the tasks this dataset was collected on (goals_file=...)"
    )


def import_metadt_pickle(
    path: str | Path, data_dir: str | Path, family: Any, task_id: int, quality: str,
    goals_file: str | Path | None = None,
) -> Path:
    """Convert one Meta-DT pickle into the Minari dataset of (family, task, quality); returns its folder.

    ``goals_file`` is Meta-DT's task file (default: found beside the pickle, :func:`find_goals_file`).
    Its goal for ``task_id`` must equal the family's parameters within 1e-6, else a DataError:
    build the family from that file (``family_tasks=...``, ``get_family(name, tasks_file=...)``).
    A file with another number of tasks than the family is a ConfigError.
    """
    fam = _as_family(family)
    fam.check_task(task_id)
    goals = Path(goals_file) if goals_file is not None else find_goals_file(path)
    check_goals(goals, fam, [task_id])
    episodes = read_metadt_pickle(path, task_id, fam.max_episode_steps)
    return write_task_dataset(data_dir, fam, task_id, quality, episodes, source_record(path, goals))


def check_goals(goals: Path, fam: Any, tasks: list[int]) -> None:
    """Meta-DT's task file ``goals`` must give each of ``tasks`` the family's parameters (within 1e-6)."""
    from lpdt.envs.tasks_file import TOLERANCE, read_tasks_file, same_params

    params = read_tasks_file(goals, fam)
    for t in tasks:
        theirs, ours = params[int(t)], fam.task_params(t)
        if not same_params(theirs, ours):
            raise DataError(
                f"{goals} gives task {t} the parameters {theirs}, but family {fam.name!r} has {ours} "
                f"(tolerance {TOLERANCE}); build the family from that file (config family_tasks={goals}, "
                f"or get_family({fam.name!r}, tasks_file=...)) and import again"
            )


def source_record(path: str | Path, goals: Path | None = None) -> dict[str, Any]:
    """Provenance of an imported dataset (stored in its lpdt record): the file, its sha256, the goals file."""
    rec = {"source": "metadt_pickle", "source_file": str(Path(path).name), "source_sha256": sha256_file(path)}
    if goals is not None:
        rec.update(goals_file=str(goals.absolute()), goals_sha256=sha256_file(goals))
    return rec
