"""The method families (one package each) and the named methods built on them.

- ``lpdt.methods.dt`` — the prompt decision transformers: Prompt-DT and every LPDT variant (``dt``),
  Prompt-/LPDT-Reinformer (``reinformer``), Elastic DT (``edt``): model, regulariser, losses, sampler, policies
  and their KV-cached fast twins, prompt selection, the learner;
- ``lpdt.methods.metadt`` — Meta-DT (``metadt``): its options, world model and stage, sampler, complementary
  prompt and policy, learner (built on the DT family);
- ``lpdt.methods.context`` — the context-based offline meta-RL baselines CORRO (``corro``) and CSRO (``csro``):
  options, SAC pieces, encoders, the shared transitions / contexts / policy, one learner each.

Each family registers its variants, options section and named methods with :mod:`lpdt.registry` when it is
imported; nothing outside these packages knows a method by name (``docs/design.md``, §2).

**Named methods** (:data:`METHODS`): the override sets that turn one preset into each compared method — one
table for benchmarks, sweeps and docs, so "Prompt-DT vs LPDT vs its control" means the same thing everywhere.
Each is a list of ``section.key=value`` overrides applied on top of a preset; the LM (``model.backbone.lm``),
its truncation and the training budget come from the preset. Each family registers its own
(:func:`lpdt.registry.register_named`); what they are is said in its package's docstring.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping

from lpdt import registry
from lpdt.errors import ConfigError


class _Named(Mapping[str, list[str]]):
    """Method name -> overrides, read from the registry on each access (every family registered first)."""

    def __getitem__(self, name: str) -> list[str]:
        return registry.named_methods()[name]

    def __iter__(self) -> Iterator[str]:
        return iter(registry.named_methods())

    def __len__(self) -> int:
        return len(registry.named_methods())

    def __repr__(self) -> str:
        return repr(registry.named_methods())


METHODS: Mapping[str, list[str]] = _Named()
"""Method name -> overrides (every registered family's named methods, in registration order)."""


def method_overrides(name: str) -> list[str]:
    """The overrides of method ``name``; an unknown name is a ConfigError listing the known ones."""
    named = registry.named_methods()
    if name not in named:
        raise ConfigError(f"unknown method {name!r}; known methods: {', '.join(named)}")
    return list(named[name])
