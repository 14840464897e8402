"""Task families and their registry (docs/design.md, §5).

>>> from lpdt.envs import get_family, list_families
>>> fam = get_family("point_robot")
>>> env = fam.make_env(fam.test_tasks[0])
>>> fam = get_family("point_robot", tasks_file="datasets/PointRobot-v0/task_goals.npy")  # doctest: +SKIP

Families are looked up lazily, so a family whose optional dependency (MuJoCo,
Meta-World) is missing fails only when it is asked for, with the install
command in the message.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium as gym

from lpdt.envs.base import TaskFamily
from lpdt.errors import ConfigError, MissingDependency

# name -> "module:factory"; factories take no arguments (``ml1/<task>`` is special-cased)
_FAMILIES: dict[str, str] = {
    "point_robot": "lpdt.envs.point_robot:PointRobotFamily",
    "cheetah_vel": "lpdt.envs.cheetah:CheetahVelFamily",
    "cheetah_dir": "lpdt.envs.cheetah:CheetahDirFamily",
    "ant_dir": "lpdt.envs.ant:AntDirFamily",
    "reach": "lpdt.envs.metaworld:ReachFamily",
    "ml1/*": "lpdt.envs.metaworld:ML1Family",
}
# (gym id, entry point, max_episode_steps)
_GYM_IDS: list[tuple[str, str, int]] = [
    ("lpdt/PointRobot-v0", "lpdt.envs.point_robot:PointRobotEnv", 20),
    ("lpdt/CheetahVel-v0", "lpdt.envs.cheetah:CheetahVelEnv", 200),
    ("lpdt/CheetahDir-v0", "lpdt.envs.cheetah:CheetahDirEnv", 200),
    ("lpdt/AntDir-v0", "lpdt.envs.ant:AntDirEnv", 200),
    ("lpdt/Reach-v0", "lpdt.envs.metaworld:MetaWorldML1Env", 500),
    ("lpdt/ML1-v0", "lpdt.envs.metaworld:MetaWorldML1Env", 500),
]
_EXTRA_HINT: dict[str, str] = {
    "cheetah_vel": "install it with: pip install -r requirements/envs.txt (or pip install 'lpdt[mujoco]')",
    "cheetah_dir": "install it with: pip install -r requirements/envs.txt (or pip install 'lpdt[mujoco]')",
    "ant_dir": "install it with: pip install -r requirements/envs.txt (or pip install 'lpdt[mujoco]')",
    "reach": "install it with: pip install -r requirements/envs.txt (or pip install 'lpdt[metaworld]')",
    "ml1/*": "install it with: pip install -r requirements/envs.txt (or pip install 'lpdt[metaworld]')",
}
_CACHE: dict[str, TaskFamily] = {}


def register_family(name: str, factory: str, gym_ids: list[tuple[str, str, int]] = (), hint: str = "") -> None:
    """Add a family to the registry (used by our own modules and by plug-ins)."""
    _FAMILIES[name] = factory
    _GYM_IDS.extend(gym_ids)
    if hint:
        _EXTRA_HINT[name] = hint
    _register_gym_ids()


def _register_gym_ids() -> None:
    for env_id, entry, steps in _GYM_IDS:
        if env_id not in gym.registry:
            gym.register(id=env_id, entry_point=entry, max_episode_steps=steps, disable_env_checker=True)


def list_families() -> list[str]:
    """Names accepted by :func:`get_family` (``ml1/<task>`` accepts any Meta-World ML1 task)."""
    return sorted(_FAMILIES)


def _load(spec: str) -> Callable[..., TaskFamily]:
    module, attr = spec.split(":")
    return getattr(importlib.import_module(module), attr)


def get_family(name: str, tasks_file: str | Path = "") -> TaskFamily:
    """The family called ``name``; an unknown name raises ``ConfigError`` (a ``ValueError``) listing the known ones.

    ``tasks_file`` (config ``family_tasks``) takes the task parameters from a file — Meta-DT's
    ``task_goals.npy`` / ``task_goals.pkl`` / ``task_info.json`` or a JSON list of lpdt
    task-parameter dicts (:mod:`lpdt.envs.tasks_file`) — instead of the family's seed; the
    file is read on every call, and a wrong number of tasks is a ``ConfigError``.
    """
    fam = _CACHE.get(name) or _build(name)
    return fam.with_tasks_file(tasks_file) if str(tasks_file) else fam


def family_from_config(cfg: Any) -> TaskFamily:
    """The family of a :class:`lpdt.config.Config`: ``cfg.family`` with tasks from ``cfg.family_tasks``.

    Every command that has a config (collect, train, eval, demo) builds its family here.
    """
    return get_family(cfg.family, tasks_file=getattr(cfg, "family_tasks", "") or "")


def check_family_name(name: str, what: str = "task family") -> None:
    """A ConfigError (with the closest known name) when ``name`` is no family of the registry; imports nothing."""
    if (name.startswith("ml1/") and "ml1/*" in _FAMILIES) or name in _FAMILIES:
        return
    import difflib

    close = difflib.get_close_matches(name, list_families(), n=1)
    hint = f"did you mean {close[0]}? " if close else ""
    raise ConfigError(f"unknown {what} {name!r}; {hint}known families: {', '.join(list_families())}")


def _build(name: str) -> TaskFamily:
    _register_gym_ids()
    check_family_name(name)
    if name.startswith("ml1/") and "ml1/*" in _FAMILIES:
        factory, args = _FAMILIES["ml1/*"], (name.split("/", 1)[1],)
    else:
        factory, args = _FAMILIES[name], ()
    try:
        fam = _load(factory)(*args)
    except ImportError as e:  # optional dependency missing
        hint = _EXTRA_HINT.get(name.split("/")[0] + ("/*" if name.startswith("ml1/") else ""), "")
        raise MissingDependency(f"family {name!r} needs an optional dependency ({e.name}); {hint}".strip()) from e
    _CACHE[name] = fam
    return fam


_register_gym_ids()

__all__ = ["TaskFamily", "check_family_name", "family_from_config", "get_family", "list_families", "register_family"]
