"""Per-task reference returns for normalised scores: 0 = a uniform random policy, 100 = the expert data.

``normalized_score(ret, random, expert) = 100 * (ret - random) / (expert - random)`` (the D4RL
convention, per task). The references live in the family's manifest under ``"references"``::

    "references": {
      "protocol": {"random_policy": "uniform", "random_episodes": 20, "random_seeds": [0, 1, 2],
                   "expert_quality": "expert"},
      "random": {"<task>": mean return of the random policy},
      "expert": {"<task>": mean episode return of the task's expert dataset},
      "expert_sha256": {"<task>": sha256 of the expert data file the number was computed from}
    }

They are computed once, at the end of a collection (:func:`lpdt.collect.pipeline.collect`) or
an import, and read back afterwards (:func:`reference_returns`). A cached expert number whose
data file changed since (re-collected) and any number made under another protocol are recomputed.

The random policy follows :func:`lpdt.eval.evaluate.random_reference`: uniform actions in the
action box, one :func:`~lpdt.envs.rollout.run_batched` over all the asked tasks × episodes, for
each seed of :data:`REFERENCE_SEEDS`; a task's number is the mean over seeds of its mean episode
return. (Env seeds and the action stream follow the position in the batch, so a task's number
depends on which tasks were computed together only through sampling noise.)
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from lpdt.data.layout import MANIFEST_FILE, _jsonable, family_dir
from lpdt.errors import DataError

if TYPE_CHECKING:
    from lpdt.envs.base import TaskFamily

REFERENCE_EPISODES = 20
"""Random-policy episodes per task and seed."""
REFERENCE_SEEDS = (0, 1, 2)
"""Seeds of the random-policy rollouts (policy RNG and env reset seeds)."""
REFERENCE_QUALITY = "expert"
"""Dataset quality whose mean episode return scores 100."""


def reference_protocol() -> dict[str, Any]:
    """How the references are made (stored beside the numbers; a different protocol means recompute)."""
    return {"random_policy": "uniform", "random_episodes": REFERENCE_EPISODES,
            "random_seeds": list(REFERENCE_SEEDS), "expert_quality": REFERENCE_QUALITY}


def random_returns(family: TaskFamily, tasks: Sequence[int]) -> dict[int, float]:
    """Mean return of a uniform random policy per task (the protocol of ``random_reference``)."""
    from lpdt.envs.rollout import RandomPolicy, run_batched  # lazily: lpdt.eval imports lpdt.data

    tasks = [int(t) for t in tasks]
    low, high = family.action_bounds()
    per_seed = [run_batched(family, tasks, REFERENCE_EPISODES, RandomPolicy(low, high, s), s).returns.mean(1)
                for s in REFERENCE_SEEDS]  # each [n_tasks]
    means = np.mean(np.stack(per_seed), axis=0)  # [n_tasks]
    return {t: float(m) for t, m in zip(tasks, means, strict=True)}


def expert_returns(data_dir: str | Path, family: TaskFamily, tasks: Sequence[int]) -> dict[int, float]:
    """Mean episode return of each task's expert dataset (missing dataset -> DataError with the fix)."""
    from lpdt.data.storage import load_episodes

    eps = load_episodes(data_dir, family, REFERENCE_QUALITY, [int(t) for t in tasks])
    return {t: float(np.mean([e.ret for e in es])) for t, es in eps.items()}


def compute_references(data_dir: str | Path, family: TaskFamily, tasks: Sequence[int]) -> dict[str, dict[str, float]]:
    """``{"random": {"<task>": random-policy mean return}, "expert": {"<task>": expert data mean return}}``."""
    tasks = [int(t) for t in tasks]
    for t in tasks:
        family.check_task(t)
    expert = expert_returns(data_dir, family, tasks)  # first: a missing dataset fails before any rollout
    rnd = random_returns(family, tasks) if tasks else {}
    return {"random": {str(t): rnd[t] for t in tasks}, "expert": {str(t): expert[t] for t in tasks}}


def reference_returns(
    data_dir: str | Path, family: TaskFamily, tasks: Sequence[int] | None = None
) -> dict[str, dict[str, float]]:
    """The references of ``tasks`` (default: all the family's) from the manifest's ``"references"`` entry.

    Tasks missing there (or stale: other protocol, expert data file changed) are computed once,
    together, and written into the manifest atomically. Needs the family's manifest
    (:func:`lpdt.data.storage.read_manifest`'s error otherwise).
    """
    from lpdt.data.storage import check_task_params, dataset_info, read_manifest
    from lpdt.utils import atomic_write_json

    tasks = [int(t) for t in (family.all_tasks if tasks is None else tasks)]
    manifest = read_manifest(data_dir, family.name)
    check_task_params(data_dir, family, tasks)  # cached numbers of other tasks than the family's are an error
    ref = manifest.get("references") or {}
    if ref.get("protocol") != reference_protocol():
        ref = {}
    ref = {"protocol": reference_protocol(), **{k: dict(ref.get(k) or {}) for k in ("random", "expert",
                                                                                     "expert_sha256")}}

    def current_sha(t: int) -> str | None:
        info = dataset_info(data_dir, family.name, t, REFERENCE_QUALITY)
        return None if info is None else info["sha256"]

    shas = {t: current_sha(t) for t in tasks}
    todo = [t for t in tasks if str(t) not in ref["random"] or str(t) not in ref["expert"]
            or shas[t] is None or ref["expert_sha256"].get(str(t)) != shas[t]]
    if todo:
        new = compute_references(data_dir, family, todo)
        for t in todo:
            ref["random"][str(t)] = new["random"][str(t)]
            ref["expert"][str(t)] = new["expert"][str(t)]
            ref["expert_sha256"][str(t)] = shas[t]
        manifest["references"] = ref
        atomic_write_json(family_dir(data_dir, family.name) / MANIFEST_FILE, _jsonable(manifest))
    return {k: {str(t): float(ref[k][str(t)]) for t in tasks} for k in ("random", "expert")}


def normalized_score(ret: float, random: float, expert: float) -> float:
    """``100 * (ret - random) / (expert - random)``: 0 for the random policy, 100 for the expert data."""
    if not all(math.isfinite(float(x)) for x in (ret, random, expert)):
        raise DataError(f"normalized_score needs finite numbers, got return {ret}, random {random}, expert {expert}")
    if float(expert) == float(random):
        raise DataError(
            f"the expert reference equals the random reference ({expert}): the normalised score is undefined; "
            "the expert data is no better than a random policy — re-collect with more SAC steps "
            "(collect.sac_steps) or report raw returns"
        )
    return 100.0 * (float(ret) - float(random)) / (float(expert) - float(random))
