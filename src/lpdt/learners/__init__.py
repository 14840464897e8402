"""The method seam: the :class:`~lpdt.learners.base.Learner` interface and the resumable stage runner.

A method family (``lpdt/methods/<family>/``) implements a :class:`Learner` per ``model.variant`` and
registers it with :func:`lpdt.registry.register`; the harness finds it with :func:`lpdt.registry.get_learner`
(re-exported here). Its stages before the main one (Meta-DT's world model, CORRO's CVAE and encoder) run on
:func:`lpdt.learners.stage.run_stage`.
"""

from __future__ import annotations

from lpdt.learners.base import Learner, TestPrompts, TrainingData
from lpdt.registry import foreign_sections, get_learner

__all__ = ["Learner", "TestPrompts", "TrainingData", "foreign_sections", "get_learner"]
