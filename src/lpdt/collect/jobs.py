"""One collection job: train SAC on some tasks, score checkpoints, choose, roll out, write.

A job is a plain function of picklable arguments (a config dict, task ids, what is still
missing per task), so the same code runs in-process, in a spawned pool worker or as a Ray
task. Choice of checkpoints (per task, from ``checkpoint_eval_episodes`` deterministic
episodes per checkpoint):

- ``expert``: the best-scoring checkpoint (the earliest among equals);
- ``medium``: the first checkpoint whose score reaches ``medium_fraction`` of the way from
  the *first* checkpoint's score to the best one's, i.e. ``s >= s0 + f * (s_best - s0)``
  (with f = 0.5: "half-way trained"; it may coincide with the expert when learning is sudden);
- ``mixed``: fresh stochastic episodes, ``round(episodes * mixed_expert_share)`` from the expert
  and the rest from the medium checkpoint, interleaved evenly so that every ratio prefix keeps
  about the same share;
- ``replay``: the agent's own training episodes, the last ``episodes`` of them in training
  order (all of them when training made fewer);
- ``prompt``: ``prompt_episodes`` expert episodes with their own rollout seed.
"""

from __future__ import annotations

import contextlib
import sys
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from lpdt.collect.policy import Policy, TaskCheckpoints, load_task_checkpoints, rollout, save_task_checkpoints
from lpdt.data.storage import PROMPT, Episode, family_dir, write_task_dataset

#: CollectConfig keys that do not change a task's data (resume ignores them)
NON_DATA_KEYS = ("tasks", "workers", "executor", "qualities")
_PURPOSE = {"eval": 1, "medium": 2, "expert": 3, "mixed-medium": 4, "mixed-expert": 5, PROMPT: 6, "train": 7}


def fingerprint(collect_cfg: dict[str, Any], sac_steps: int) -> dict[str, Any]:
    """The settings that determine a task's data; stored with every dataset and checkpoint file."""
    fp = {k: v for k, v in collect_cfg.items() if k not in NON_DATA_KEYS}
    fp["sac_steps"] = int(sac_steps)
    return fp


def task_seed(seed: int, task_id: int, purpose: str) -> int:
    """A 31-bit seed for one (collection seed, task, purpose)."""
    return int(np.random.SeedSequence([int(seed), int(task_id), _PURPOSE[purpose]]).generate_state(1)[0] >> 1)


def checkpoint_path(data_dir: str | Path, family_name: str, task_id: int) -> Path:
    """Where one task's SAC checkpoints live: ``<slug>/sac/task-07.safetensors``."""
    return family_dir(data_dir, family_name) / "sac" / f"task-{int(task_id):02d}.safetensors"


def choose_checkpoints(steps: Sequence[int], scores: Sequence[float], medium_fraction: float) -> tuple[int, int]:
    """``(medium_step, expert_step)`` from per-checkpoint scores (see module docstring)."""
    if not steps or len(steps) != len(scores):
        raise ValueError("need one score per checkpoint step")
    s = np.asarray(scores, np.float64)
    best = int(np.argmax(s))
    threshold = s[0] + float(medium_fraction) * (s[best] - s[0])
    medium = int(np.nonzero(s >= threshold - 1e-12)[0][0])
    return int(steps[medium]), int(steps[best])


def mixed_order(n: int, expert_share: float) -> np.ndarray:
    """Boolean ``[n]``: True where the mixed dataset takes an expert episode, spread evenly."""
    k = np.arange(n + 1)
    return np.diff(np.floor(k * float(expert_share) + 1e-9)).astype(bool)


@contextlib.contextmanager
def matmul_precision(level: str) -> Iterator[None]:
    """Set ``torch.set_float32_matmul_precision`` for the block, then restore it."""
    old = torch.get_float32_matmul_precision()
    torch.set_float32_matmul_precision(level)
    try:
        yield
    finally:
        torch.set_float32_matmul_precision(old)


def worker_setup() -> None:
    """Collection worker processes (pool, Ray): one torch thread each; keep freed memory for reuse."""
    torch.set_num_threads(1)
    _tune_malloc()


def _tune_malloc() -> None:
    """Linux/glibc: stop returning big freed blocks to the OS after every SAC step.

    Each batched update allocates many multi-MB activations; with glibc's defaults they are
    mmap'ed and unmapped each time, so every step pays fresh page faults (~10% of the time).
    Only called in collection worker processes.
    """
    if not sys.platform.startswith("linux"):
        return
    try:
        import ctypes

        libc = ctypes.CDLL("libc.so.6")
        m_trim_threshold, m_top_pad, m_mmap_threshold = -1, -2, -3
        libc.mallopt(m_mmap_threshold, 1 << 30)
        libc.mallopt(m_trim_threshold, 1 << 30)
        libc.mallopt(m_top_pad, 64 << 20)
    except (OSError, AttributeError):
        pass


def _load_valid(path: Path, fp: dict[str, Any]) -> TaskCheckpoints | None:
    """Reuse a checkpoint file only when it was made with the same data settings."""
    if not path.is_file():
        return None
    try:
        ck = load_task_checkpoints(path)
    except Exception:  # an unreadable file is simply retrained (and overwritten)
        return None
    return ck if ck.meta.get("fingerprint") == fp else None


def _train(cfg: Any, fam: Any, tasks: list[int], steps: int, fp: dict[str, Any],
           progress: Callable[[str, int], None] | None) -> None:
    """Train SAC for ``tasks`` and save one checkpoint file per task."""
    from lpdt.collect.sac_ensemble import train_ensemble
    from lpdt.collect.sac_sb3 import train_sb3
    from lpdt.utils import resolve_device

    c = cfg.collect
    keep = c.episodes  # always kept (small), so adding the replay quality later needs no retraining
    meta = {"fingerprint": fp, "backend": c.backend, "family": fam.name}
    with matmul_precision(c.matmul_precision):
        if c.backend == "ensemble":
            prog = None if progress is None else (lambda n: progress("sac", n * len(tasks)))
            seed = int(np.random.SeedSequence([c.seed, *tasks]).generate_state(1)[0] >> 1)
            res = train_ensemble(fam, tasks, steps, c, seed, resolve_device(cfg.device), keep, prog)
            for i, t in enumerate(tasks):
                save_task_checkpoints(checkpoint_path(cfg.data_dir, fam.name, t), t, res.task_slice(i),
                                      res.episodes.get(t, []), res.low, res.high, {**meta, "train_seed": seed})
        else:
            prog = None if progress is None else (lambda n: progress("sac", n))
            for t in tasks:
                seed = task_seed(c.seed, t, "train")
                res = train_sb3(fam, t, steps, c, seed, keep, prog)
                save_task_checkpoints(checkpoint_path(cfg.data_dir, fam.name, t), t, res.actor,
                                      res.episodes.get(t, []), res.low, res.high, {**meta, "train_seed": seed})


def _roll(fam: Any, cks: dict[int, TaskCheckpoints], choice: dict[int, int], tasks: list[int], n: int,
          purpose: str, seed: int, envs: dict, deterministic: bool = False) -> dict[int, list[Episode]]:
    """``n`` episodes per task from the chosen checkpoint step of each task."""
    if n <= 0 or not tasks:
        return {t: [] for t in tasks}
    pol = Policy.stack([cks[t].policy(choice[t]) for t in tasks])
    seeds = [task_seed(seed, t, purpose) for t in tasks]
    out = rollout(pol, fam, tasks, n, deterministic, seeds, envs)
    return dict(zip(tasks, out, strict=True))


def run_job(
    config: dict[str, Any],
    task_ids: Sequence[int],
    needed: dict[int, list[str]],
    progress: Callable[[str, int], None] | None = None,
    setup_worker: bool = False,
) -> list[dict[str, Any]]:
    """Collect the ``needed`` datasets (qualities and/or ``prompt``) of ``task_ids``.

    ``config`` is ``lpdt.config.to_dict(cfg)``. Checkpoint files made with the same data
    settings are reused (no retraining). ``progress(kind, n)`` reports ``("sac", env steps
    summed over tasks)`` and ``("data", datasets written)``. ``setup_worker`` runs
    :func:`worker_setup` first (for Ray tasks). Returns one summary per task.
    """
    if setup_worker:
        worker_setup()
    from lpdt.config import config_from_dict, to_dict
    from lpdt.envs import get_family

    cfg = config_from_dict(config)
    c = cfg.collect
    fam = get_family(cfg.family)
    tasks = [int(t) for t in task_ids]
    steps = int(c.sac_steps or fam.sac_steps)
    fp = fingerprint(to_dict(c), steps)
    cks = {t: _load_valid(checkpoint_path(cfg.data_dir, fam.name, t), fp) for t in tasks}
    to_train = [t for t in tasks if cks[t] is None or ("replay" in needed.get(t, []) and not cks[t].episodes)]
    if progress is not None and len(to_train) < len(tasks):
        progress("sac", steps * (len(tasks) - len(to_train)))  # reused checkpoints count as done
    if to_train:
        _train(cfg, fam, to_train, steps, fp, progress)
        for t in to_train:
            cks[t] = load_task_checkpoints(checkpoint_path(cfg.data_dir, fam.name, t))

    envs: dict[int, list[Any]] = {}
    # score every checkpoint of every task: deterministic episodes, same reset seeds per task
    scores: dict[int, dict[int, float]] = {t: {} for t in tasks}
    all_steps = sorted({s for t in tasks for s in cks[t].steps})
    for s in all_steps:
        rows = [t for t in tasks if s in cks[t].actor]
        eps = _roll(fam, cks, {t: s for t in rows}, rows, c.checkpoint_eval_episodes, "eval", c.seed, envs, True)
        for t in rows:
            scores[t][s] = float(np.mean([e.ret for e in eps[t]]))
    med, exp = {}, {}
    for t in tasks:
        st = cks[t].steps
        med[t], exp[t] = choose_checkpoints(st, [scores[t][s] for s in st], c.medium_fraction)

    want = {q: [t for t in tasks if q in needed.get(t, [])] for q in ("medium", "expert", "mixed", "replay", PROMPT)}
    n = c.episodes
    n_exp = int(mixed_order(n, c.mixed_expert_share).sum())
    got: dict[str, dict[int, list[Episode]]] = {
        "medium": _roll(fam, cks, med, want["medium"], n, "medium", c.seed, envs),
        "expert": _roll(fam, cks, exp, want["expert"], n, "expert", c.seed, envs),
        PROMPT: _roll(fam, cks, exp, want[PROMPT], c.prompt_episodes, PROMPT, c.seed, envs),
    }
    mix_m = _roll(fam, cks, med, want["mixed"], n - n_exp, "mixed-medium", c.seed, envs)
    mix_e = _roll(fam, cks, exp, want["mixed"], n_exp, "mixed-expert", c.seed, envs)
    order = mixed_order(n, c.mixed_expert_share)
    got["mixed"] = {}
    for t in want["mixed"]:
        it_m, it_e = iter(mix_m[t]), iter(mix_e[t])
        got["mixed"][t] = [next(it_e) if is_e else next(it_m) for is_e in order]
    got["replay"] = {t: cks[t].episodes[-n:] for t in want["replay"]}
    for group in envs.values():
        for env in group:
            env.close()

    summaries = []
    for t in tasks:
        sc = {str(s): scores[t][s] for s in cks[t].steps}
        base = {"fingerprint": fp, "backend": c.backend, "sac_steps": steps, "collect_seed": c.seed,
                "train_seed": cks[t].meta.get("train_seed"), "checkpoint_scores": sc,
                "medium_step": med[t], "expert_step": exp[t]}
        written = []
        for q in ("medium", "expert", "mixed", "replay", PROMPT):
            if t not in got[q]:
                continue
            if q == "replay":
                extra = {"source": "sac training episodes", "checkpoint_step": None}
            elif q == "mixed":
                extra = {"checkpoint_step": [med[t], exp[t]], "expert_share": c.mixed_expert_share,
                         "rollout_seed": [task_seed(c.seed, t, "mixed-medium"), task_seed(c.seed, t, "mixed-expert")]}
            else:
                step = med[t] if q == "medium" else exp[t]
                extra = {"checkpoint_step": step, "checkpoint_score": scores[t][step],
                         "rollout_seed": task_seed(c.seed, t, q)}
            write_task_dataset(cfg.data_dir, fam, t, q, got[q][t], {**base, **extra, "stochastic": q != "replay"})
            written.append(q)
            if progress is not None:
                progress("data", 1)
        summaries.append({"task_id": t, "medium_step": med[t], "expert_step": exp[t],
                          "medium_score": scores[t][med[t]], "expert_score": scores[t][exp[t]], "written": written})
    return summaries
