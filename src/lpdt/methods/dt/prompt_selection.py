"""Prompt selection at test time by online return (paper §4.4 "Advanced prompt sampling", Table 7).

Random selection (one random expert prompt episode, a random K*-step window) is lpdt's
default. ``eval.prompt=select`` instead draws ``select_candidates`` candidate prompts per
test task from its demonstration (prompt) set, rolls each out for ``select_episodes``
online episodes, keeps the candidate with the highest mean return and evaluates with
it. The online episodes are the price: the result JSON reports them as
``online_episodes_used`` beside the score.

All candidates of all tasks are scored in **one** batched rollout (envs = tasks ×
candidates × episodes, one forward — or the variant's fixed few — per env step), with
env seeds offset from the evaluation's so that selection never sees the evaluation
episodes' initial states.

Choices the paper leaves open: candidates are distinct prompt episodes while the set
has enough (then it repeats), each with its own random window; ties go to the first
candidate; the budget is per test task and evaluation seed.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from lpdt.data.storage import Episode
from lpdt.envs.base import TaskFamily
from lpdt.envs.rollout import Policy, run_batched
from lpdt.errors import ConfigError
from lpdt.methods.dt.policy import prompt_window

SELECT_SEED_OFFSET = 10_007
"""Selection rollouts use env seed ``seed + SELECT_SEED_OFFSET`` (evaluation uses ``seed``)."""

Window = dict[str, np.ndarray]


@dataclass
class Selection:
    """Outcome of prompt selection for a set of test tasks."""

    chosen: dict[int, Window]
    """The winning prompt window of each task."""
    index: dict[int, int]
    """Which candidate won, per task."""
    scores: dict[int, list[float]]
    """Mean online return of every candidate, per task."""
    online_episodes: int
    """Online episodes spent on selection (tasks × candidates × episodes)."""


def draw_candidates(
    prompt_eps: Sequence[Episode], n: int, length: int, rng: np.random.Generator, rtg: str = "episode",
    window: str = "random",
) -> list[Window]:
    """``n`` candidate windows: distinct episodes of the prompt set while it lasts, each window drawn as
    in training (``rtg``, ``window``: :func:`lpdt.methods.dt.policy.prompt_window`)."""
    k = len(prompt_eps)
    order = np.concatenate([rng.permutation(k) for _ in range(-(-n // k))])[:n]  # [n] episode ids
    return [prompt_window(prompt_eps[int(i)], length, rng, rtg, window) for i in order]


def select_prompts(
    family: TaskFamily, tasks: Sequence[int], candidates: Mapping[int, Sequence[Window]],
    make_policy: Callable[[list[Window]], Policy], episodes: int, seed: int,
) -> Selection:
    """Score every candidate of every task with ``episodes`` online episodes; keep the best per task.

    ``make_policy(env_prompts)`` builds a policy whose env i is prompted by ``env_prompts[i]``.
    """
    tasks = [int(t) for t in tasks]
    counts = {len(candidates[t]) for t in tasks}
    if len(counts) != 1:
        raise ValueError(f"every task needs the same number of candidates, got {sorted(counts)}")
    C = counts.pop()
    if C < 1 or episodes < 1:
        raise ConfigError(f"eval.select_candidates ({C}) and eval.select_episodes ({episodes}) must be >= 1")
    flat_tasks = [t for t in tasks for _ in range(C)]  # [T*C]: task-major, then candidate
    env_prompts = [candidates[t][c] for t in tasks for c in range(C) for _ in range(episodes)]  # [T*C*E]
    res = run_batched(family, flat_tasks, episodes, make_policy(env_prompts), seed + SELECT_SEED_OFFSET)
    means = res.returns.mean(1).reshape(len(tasks), C)  # [T, C]
    best = means.argmax(1)  # [T], first on ties
    return Selection(
        chosen={t: candidates[t][int(b)] for t, b in zip(tasks, best, strict=True)},
        index={t: int(b) for t, b in zip(tasks, best, strict=True)},
        scores={t: [float(x) for x in row] for t, row in zip(tasks, means, strict=True)},
        online_episodes=len(tasks) * C * episodes,
    )
