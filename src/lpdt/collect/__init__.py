"""Behaviour data collection (docs/design.md, §4): SAC per task, checkpoints, rollouts, per-task jobs.

>>> from lpdt.config import make_config
>>> from lpdt.collect.pipeline import collect
>>> data_dir = collect(make_config(overrides=["family=point_robot"]))  # doctest: +SKIP

Modules: :mod:`~lpdt.collect.policy` (the checkpoint format and the policy used for
rollouts), :mod:`~lpdt.collect.sac_ensemble` (every task's SAC in one batched network, the
fast path), :mod:`~lpdt.collect.sac_sb3` (one Stable-Baselines3 SAC per task, the
reference path), :mod:`~lpdt.collect.jobs` (one job: train, score, choose, roll out, write)
and :mod:`~lpdt.collect.pipeline` (executors, resume, progress, manifest).
"""
