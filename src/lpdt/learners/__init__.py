"""The registry of learners: ``model.variant`` -> its :class:`~lpdt.learners.base.Learner`.

``get_learner(cfg)`` is how every part of lpdt finds what is method-specific (``learners/base.py``).
A learner registers itself with :func:`register` when its module is imported; :func:`_load` imports
every module that defines one, so the registry is complete before the first lookup.
"""

from __future__ import annotations

import dataclasses
import importlib

from lpdt.config import Config, ModelConfig
from lpdt.errors import ConfigError
from lpdt.learners.base import Learner, TestPrompts, TrainingData

__all__ = ["LEARNERS", "Learner", "TestPrompts", "TrainingData", "foreign_sections", "get_learner", "register"]

LEARNERS: dict[str, Learner] = {}
"""``model.variant`` -> its learner (one instance; learners hold no state)."""

_MODULES = ("lpdt.learners.dt", "lpdt.learners.corro", "lpdt.learners.csro")
"""The modules that register learners."""


def register(cls: type[Learner]) -> type[Learner]:
    """Class decorator: register a learner under its ``variant`` (a second one for a variant is an error)."""
    if not cls.variant:
        raise TypeError(f"{cls.__name__} has no variant")
    if cls.variant in LEARNERS and type(LEARNERS[cls.variant]) is not cls:
        raise TypeError(f"two learners for model.variant={cls.variant!r}: {type(LEARNERS[cls.variant]).__name__} "
                        f"and {cls.__name__}")
    LEARNERS[cls.variant] = cls()
    return cls


def _load() -> None:
    for mod in _MODULES:
        importlib.import_module(mod)


def get_learner(cfg: Config | ModelConfig | str) -> Learner:
    """The learner of a config, a model config or a ``model.variant`` name; an unknown one is a ConfigError."""
    variant = cfg if isinstance(cfg, str) else (cfg.model if isinstance(cfg, Config) else cfg).variant
    if variant not in LEARNERS:
        _load()
    if variant not in LEARNERS:
        raise ConfigError(f"model.variant={variant!r} has no learner; known: {', '.join(sorted(LEARNERS))}")
    return LEARNERS[variant]


def model_sections() -> tuple[str, ...]:
    """The option groups of ``model`` that belong to one learner (every nested section but the backbone)."""
    return tuple(f.name for f in dataclasses.fields(ModelConfig)
                 if f.default_factory is not dataclasses.MISSING and f.name != "backbone")


def foreign_sections(variant: str) -> tuple[str, ...]:
    """The ``model.<section>`` groups that a run of ``variant`` does not read (other learners' options)."""
    own = get_learner(variant).sections
    return tuple(s for s in model_sections() if s not in own)
