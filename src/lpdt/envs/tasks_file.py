"""Task parameters from a file (config ``family_tasks``): Meta-DT's task files or our own list.

Accepted files, one entry per task id ``0 .. n_tasks - 1`` of the family (``fam.n_tasks``):

* ``*.npy`` — Meta-DT's ``task_goals.npy`` (point_robot): a float array ``[n_tasks, 2]`` of
  goals ``[x, y]``; for a one-parameter family a ``[n_tasks]`` array;
* ``*.pkl`` / ``*.pickle`` — Meta-DT's ``task_goals.pkl``: a pickled list of dicts,
  ``{"velocity": v}`` (cheetah_vel), ``{"direction": ±1}`` (cheetah_dir; Meta-DT's file lists the two
  directions twice, as train tasks 0–1 and test tasks 2–3, and maps onto lpdt's two), ``{"goal": θ}``
  (ant_dir, whose parameter lpdt calls ``angle``). Unpickling can execute code: a warning says so;
* ``*.json`` — Meta-DT's ``task_info.json``, ``{"task i": {"goal": [...], "return_scale": [...]}}``
  (goal ``[x, y]`` for point_robot, ``[v]`` / ``[±1]`` / ``[θ]`` otherwise), or a JSON list of
  lpdt task-parameter dicts, e.g. ``[{"velocity": 1.2}, ...]`` (what ``fam.task_params(i)`` returns).

The family's parameter is ``fam.param_name`` with ``fam.param_size`` numbers (0: a scalar);
``fam.metadt_key`` is Meta-DT's name for it.
"""

from __future__ import annotations

import json
import pickle
import re
import warnings
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from lpdt.errors import ConfigError

if TYPE_CHECKING:
    from lpdt.envs.base import TaskFamily

TOLERANCE = 1e-6
"""Two task parameters are the same when every number differs by at most this."""
_TASK_KEY = re.compile(r"^task[ _]?(\d+)$")


def same_params(a: dict[str, Any], b: dict[str, Any], tol: float = TOLERANCE) -> bool:
    """True when two task-parameter dicts have the same keys and numbers within ``tol``."""
    if set(a) != set(b):
        return False
    for k in a:
        x, y = np.asarray(a[k], dtype=np.float64), np.asarray(b[k], dtype=np.float64)
        if x.shape != y.shape or not np.all(np.abs(x - y) <= tol):
            return False
    return True


def first_mismatch(recorded: dict[str, Any], fam: TaskFamily, tasks: list[int] | None = None
                   ) -> tuple[int, Any, dict[str, Any]] | None:
    """``(task, recorded params, family's params)`` of the first task whose params differ, or None.

    ``recorded`` maps task ids (int or str, as in manifests) to parameter dicts; tasks it lacks
    are not compared.
    """
    rec = {int(k): v for k, v in recorded.items()}
    for t in tasks if tasks is not None else fam.all_tasks:
        if int(t) in rec and not same_params(rec[int(t)], fam.task_params(int(t))):
            return int(t), rec[int(t)], fam.task_params(int(t))
    return None


def _vector_params(fam: TaskFamily, value: Any, where: str) -> dict[str, Any]:
    """``{param_name: float}`` (size 0) or ``{param_name: [floats]}`` from a number or a sequence."""
    try:
        arr = np.asarray(value, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        arr = np.zeros(0)
        value = f"{value!r} (not numbers)"
    want = max(fam.param_size, 1)
    if arr.size != want or not np.all(np.isfinite(arr)):
        shape = "one number" if fam.param_size == 0 else f"{fam.param_size} numbers"
        raise ConfigError(f"{where}: {fam.name} needs {shape} for {fam.param_name!r}, got {value!r}")
    if fam.param_size == 0:
        return {fam.param_name: float(arr[0])}
    return {fam.param_name: [float(x) for x in arr]}


def _dict_params(fam: TaskFamily, d: Any, where: str) -> dict[str, Any]:
    """One entry given as a dict: our own key (``param_name``) or Meta-DT's (``metadt_key``)."""
    if not isinstance(d, dict):
        raise ConfigError(f"{where}: expected a dict like {{{fam.param_name!r}: ...}}, got {type(d).__name__}")
    for key in dict.fromkeys(k for k in (fam.param_name, fam.metadt_key) if k):
        if key in d:
            return _vector_params(fam, d[key], where)
    raise ConfigError(
        f"{where}: has keys {sorted(d)}, but family {fam.name!r} needs {fam.param_name!r}"
        + (f" (Meta-DT: {fam.metadt_key!r})" if fam.metadt_key and fam.metadt_key != fam.param_name else "")
    )


def _entries(fam: TaskFamily, path: Path) -> list[dict[str, Any]]:
    """The file's task parameters in task-id order (count not yet checked)."""
    suffix = path.suffix.lower()
    if suffix == ".npy":
        try:
            arr = np.load(path, allow_pickle=False)
        except (OSError, ValueError) as e:
            raise ConfigError(f"family_tasks file {path} is not a readable .npy array ({e})") from None
        return [_vector_params(fam, row, f"{path} row {i}") for i, row in enumerate(np.atleast_1d(arr))]
    if suffix in (".pkl", ".pickle"):
        warnings.warn(f"loading {path} with pickle: unpickling can execute arbitrary code; only use files you trust",
                      UserWarning, stacklevel=3)
        try:
            with open(path, "rb") as f:
                data = pickle.load(f)  # noqa: S301 - Meta-DT's format; warned about above
        except (OSError, pickle.UnpicklingError, EOFError, AttributeError, ImportError, ValueError) as e:
            raise ConfigError(f"family_tasks file {path} is not a readable pickle ({e})") from None
        if isinstance(data, np.ndarray):
            return [_vector_params(fam, row, f"{path} row {i}") for i, row in enumerate(np.atleast_1d(data))]
        if not isinstance(data, (list, tuple)):
            raise ConfigError(f"family_tasks file {path}: expected a pickled list of dicts, got {type(data).__name__}")
        return [_dict_params(fam, d, f"{path} entry {i}") for i, d in enumerate(data)]
    if suffix == ".json":
        try:
            data = json.loads(path.read_text())
        except (OSError, ValueError) as e:
            raise ConfigError(f"family_tasks file {path} is not valid JSON ({e})") from None
        if isinstance(data, list):
            return [_dict_params(fam, d, f"{path} entry {i}") for i, d in enumerate(data)]
        if isinstance(data, dict):  # Meta-DT's task_info.json: {"task 0": {"goal": [...], ...}, ...}
            ids = {}
            for key, entry in data.items():
                m = _TASK_KEY.match(str(key).strip())
                if m is None or not isinstance(entry, dict) or "goal" not in entry:
                    raise ConfigError(f"family_tasks file {path}: entry {key!r} is not Meta-DT's "
                                      "'task i': {'goal': [...]} (task_info.json)")
                ids[int(m.group(1))] = entry["goal"]
            missing = sorted(set(range(len(ids))) - set(ids))
            if missing:
                raise ConfigError(f"family_tasks file {path}: task ids must run 0..{len(ids) - 1}; "
                                  f"missing 'task {missing[0]}'")
            return [_vector_params(fam, ids[i], f"{path} 'task {i}'") for i in range(len(ids))]
        raise ConfigError(f"family_tasks file {path}: expected a list or Meta-DT's task_info mapping")
    raise ConfigError(f"family_tasks file {path}: unknown format {suffix!r}; use .npy, .pkl or .json")


def read_tasks_file(path: str | Path, fam: TaskFamily) -> list[dict[str, Any]]:
    """Task parameters of every task id of ``fam`` from ``path`` (formats in the module docstring).

    A file that lists the family's tasks twice over, the second half equal to the first (Meta-DT's
    4-task Cheetah-dir ``task_goals.pkl``: +1, −1, +1, −1, train 0–1 and test 2–3), gives the first half.
    A missing or unreadable file, a malformed entry or a number of tasks other than
    ``fam.n_tasks`` is a :class:`ConfigError` naming the file and the fix.
    """
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"family_tasks file {str(path)!r} not found; give the path of a task_goals.npy / "
                          "task_goals.pkl / task_info.json, or family_tasks='' for the family's seeded tasks")
    params = _entries(fam, path)
    n = fam.n_tasks
    if len(params) == 2 * n and all(same_params(a, b) for a, b in zip(params[:n], params[n:], strict=True)):
        # the family's tasks listed twice: Meta-DT's Cheetah-dir file (+1, -1, +1, -1; its train tasks 0-1 and
        # test tasks 2-3 are the same two MDPs, with data collected separately) -> one entry per MDP
        params = params[:n]
    if len(params) != fam.n_tasks:
        raise ConfigError(
            f"family_tasks file {path} has {len(params)} tasks but family {fam.name!r} has {fam.n_tasks} "
            f"(task ids 0..{fam.n_tasks - 1}); use a file with one entry per task of the family"
        )
    return params
