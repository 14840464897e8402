"""The method registry: what each method family tells the harness, and where its code lives.

A method family is one package (``lpdt/methods/dt/``, ``lpdt/methods/metadt/``, ``lpdt/methods/context/``,
or a package of your own) that registers each of its ``model.variant`` names with :func:`register`, the way
peft maps a method name to its config class and model, or d3rlpy an algorithm to its config:

- ``learner`` — the :class:`~lpdt.learners.base.Learner` class, as ``"module:Class"`` (imported on first
  use, so reading a config never imports torch) or the class itself;
- ``section`` / ``options`` — the variant's own options section ``model.<section>`` and its frozen config
  dataclass (:class:`lpdt.config.Options` subclass), e.g. ``model.metadt`` -> ``MetaDTConfig``;
- ``check`` — its cross-field rule on the whole ``model`` section (e.g. CORRO has no prompt to regularise);
- ``eval_keys`` — the ``eval.*`` keys only it reads (e.g. ``eval.csro_context``);
- ``resume_keys`` — the config keys a resume may change for it (its stages' budgets and logging);
- ``caveats`` — ``caveats(cfg, metrics) -> [str]``: what a finished run's own metrics say against trusting
  its result (e.g. CORRO's encoder still at chance); the report marks such cells, training warns. It must
  import no torch (the report calls it on every run);
- :func:`register_named` — the named methods (override sets) built on it (``lpdt.methods.METHODS``).

The harness — config, training loop, stage runner, evaluation, run folders, sweep, report — asks this
registry (and the learner it returns) and compares no ``model.variant`` string. The built-in families are
found by module name (:data:`BUILTIN`); another installed package adds its own through the entry-point
group ``lpdt.methods`` (each entry point names a module that calls :func:`register` when imported). A test
or a script may also call :func:`register` directly.

This module imports nothing of lpdt's but the errors, so every layer can ask it.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from lpdt.errors import ConfigError

if TYPE_CHECKING:
    from lpdt.learners.base import Learner

BUILTIN = ("lpdt.methods.dt", "lpdt.methods.metadt", "lpdt.methods.context")
"""The modules of lpdt's own method families, imported (in this order) before the first lookup."""

ENTRY_POINT_GROUP = "lpdt.methods"
"""The entry-point group through which an installed package registers its methods."""


@dataclass(frozen=True)
class MethodSpec:
    """What one ``model.variant`` registered (see the module docstring)."""

    variant: str
    learner: str | type
    section: str | None = None
    options: type | None = None
    check: Callable[[Any], None] | None = None
    eval_keys: tuple[str, ...] = ()
    resume_keys: tuple[str, ...] = ()
    caveats: Callable[[Any, list[dict[str, Any]]], list[str]] | None = None
    family: str = ""
    """The module that registered it (for error messages)."""


_SPECS: dict[str, MethodSpec] = {}
_NAMED: dict[str, tuple[str, list[str]]] = {}
"""Named method -> (the family that registered it, its overrides)."""
_LEARNERS: dict[str, Learner] = {}
_loaded = False
_ordered: dict[str, MethodSpec] | None = None
""":func:`specs`' answer, kept until the next (un)registration (a config checks its fields against it)."""


def register(variant: str, learner: str | type, *, section: str | None = None, options: type | None = None,
             check: Callable[[Any], None] | None = None, eval_keys: tuple[str, ...] = (),
             resume_keys: tuple[str, ...] = (),
             caveats: Callable[[Any, list[dict[str, Any]]], list[str]] | None = None,
             family: str = "") -> MethodSpec:
    """Register ``model.variant=variant`` (its learner, its options section, its rules; module docstring).

    Registering the same spec again (a module imported twice) is a no-op; another learner for a known variant,
    or a section another variant owns, is a TypeError naming both.
    """
    if not variant or not variant.replace("-", "").replace("_", "").isalnum():
        raise TypeError(f"model.variant name {variant!r} must be letters, digits, '-' or '_'")
    if (section is None) != (options is None):
        raise TypeError(f"variant {variant!r}: give both section= and options=, or neither")
    spec = MethodSpec(variant, learner, section, options, check, tuple(eval_keys), tuple(resume_keys), caveats,
                      family)
    old = _SPECS.get(variant)
    if old is not None and old != spec:
        raise TypeError(f"model.variant={variant!r} is registered twice: by {old.family or old.learner!r} and "
                        f"{family or learner!r}")
    if section is not None:
        for other in _SPECS.values():
            if other.section == section and other.variant != variant and other.options is not options:
                raise TypeError(f"options section model.{section} of {variant!r} is already "
                                f"{other.variant!r}'s ({other.options})")
    _SPECS[variant] = spec
    _forget()
    return spec


def register_named(name: str, overrides: list[str], family: str = "") -> None:
    """Register a named method: ``name`` -> the ``section.key=value`` overrides that make it from a preset."""
    old = _NAMED.get(name)
    if old is not None and old[1] != list(overrides):
        raise TypeError(f"named method {name!r} is registered twice, with other overrides")
    _NAMED[name] = (family, list(overrides))


def _rank(family: str) -> int:
    """Built-in families first, in :data:`BUILTIN`'s order, whatever order their modules were imported in; then
    the others in registration order (so a run's config.yaml lists the options sections in one order)."""
    return BUILTIN.index(family) if family in BUILTIN else len(BUILTIN)


def _forget() -> None:
    global _ordered
    _ordered = None


def unregister(variant: str) -> None:
    """Remove a variant (its named methods stay: :func:`unregister_named`); for tests that register a method."""
    _SPECS.pop(variant, None)
    _LEARNERS.pop(variant, None)
    _forget()


def unregister_named(name: str) -> None:
    """Remove a named method (tests)."""
    _NAMED.pop(name, None)


def _load() -> None:
    """Import the built-in families and the installed plugins once (each registers itself)."""
    global _loaded
    if _loaded:
        return
    _loaded = True
    for mod in BUILTIN:
        importlib.import_module(mod)
    from importlib.metadata import entry_points  # start-up time: only when a method is first looked up

    for ep in entry_points(group=ENTRY_POINT_GROUP):
        ep.load()


def run_caveats(cfg: Any, metrics: list[dict[str, Any]]) -> list[str]:
    """The registered ``caveats`` of ``cfg.model.variant`` on a run's metrics records ([] without one)."""
    fn = spec(cfg.model.variant).caveats
    return list(fn(cfg, metrics)) if fn is not None else []


def specs() -> Mapping[str, MethodSpec]:
    """Every registered variant -> its spec: the built-in families first, then others in registration order
    (:func:`_rank`); do not modify it."""
    global _ordered
    _load()
    if _ordered is None:
        items = list(_SPECS.items())
        order = sorted(range(len(items)), key=lambda i: (_rank(items[i][1].family), i))
        _ordered = {items[i][0]: items[i][1] for i in order}
    return _ordered


def variants() -> tuple[str, ...]:
    """The allowed values of ``model.variant``."""
    return tuple(specs())


def spec(variant: str) -> MethodSpec:
    """The spec of ``variant``; an unknown one is a ConfigError listing the known ones."""
    known = specs()
    if variant not in known:
        raise ConfigError(f"model.variant={variant!r} has no learner; known: {', '.join(sorted(known))}")
    return known[variant]


def sections() -> dict[str, type]:
    """Every registered options section ``model.<name>`` -> its config class, in :func:`specs`' order."""
    return {s.section: s.options for s in specs().values() if s.section is not None}  # type: ignore[misc]


def foreign_sections(variant: str) -> tuple[str, ...]:
    """The ``model.<section>`` groups a run of ``variant`` does not read (other variants' options)."""
    own = spec(variant).section
    return tuple(s for s in sections() if s != own)


def foreign_eval_keys(variant: str) -> dict[str, tuple[str, ...]]:
    """Other variants' own ``eval.*`` keys, grouped by the options section of the variant that owns them."""
    out: dict[str, tuple[str, ...]] = {}
    for s in specs().values():
        if s.variant != variant and s.eval_keys and s.section is not None:
            out[s.section] = out.get(s.section, ()) + s.eval_keys
    return out


def resume_keys() -> tuple[str, ...]:
    """Every variant's resume-changeable keys (a stage's budget is checked by its stage)."""
    return tuple(dict.fromkeys(k for s in specs().values() for k in s.resume_keys))


def named_methods() -> dict[str, list[str]]:
    """Every named method -> its overrides (copies), in registration order."""
    _load()
    items = list(_NAMED.items())
    order = sorted(range(len(items)), key=lambda i: (_rank(items[i][1][0]), i))
    return {items[i][0]: list(items[i][1][1]) for i in order}


def get_learner(cfg: Any) -> Learner:
    """The learner of a config, a model config or a ``model.variant`` name (one instance per variant)."""
    variant = cfg if isinstance(cfg, str) else getattr(cfg, "model", cfg).variant
    s = spec(variant)
    if variant not in _LEARNERS:
        cls = s.learner
        if isinstance(cls, str):
            mod, _, name = cls.partition(":")
            cls = getattr(importlib.import_module(mod), name)
        if getattr(cls, "variant", variant) != variant:
            raise TypeError(f"learner {cls.__name__} says variant {cls.variant!r} but is registered as {variant!r}")
        _LEARNERS[variant] = cls()
    return _LEARNERS[variant]
