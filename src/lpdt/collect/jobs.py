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
- ``replay``: the agent's own training episodes: with ``collect.replay=last`` the last
  ``episodes`` of them in training order (all of them when training made fewer); with ``all``
  every one, in a seeded random order (:func:`replay_order`: every ratio prefix spans training);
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
from lpdt.errors import DataError
from lpdt.utils import glibc

#: CollectConfig keys that do not change a task's data (resume ignores them)
NON_DATA_KEYS = ("tasks", "workers", "executor", "qualities", "references", "max_envs")
_PURPOSE = {"eval": 1, "medium": 2, "expert": 3, "mixed-medium": 4, "mixed-expert": 5, PROMPT: 6, "train": 7,
            "replay": 8}


#: keys added after data had been written with this format, and the value all that data was made
#: with: at that value a key is left out of the fingerprint, so earlier datasets and checkpoints stay valid
ADDED_KEYS: dict[str, Any] = {"rollout_noise": 1.0, "task_frame": False, "overlap_updates": False,
                              "replay": "last"}
#: fingerprint keys that change only the rollouts, not SAC training: not part of a checkpoint's fingerprint
ROLLOUT_ONLY_KEYS = ("rollout_noise",)


def fingerprint(collect_cfg: dict[str, Any], sac_steps: int) -> dict[str, Any]:
    """The settings that determine a task's data; stored with every dataset (checkpoints: :func:`sac_fingerprint`)."""
    fp = {k: v for k, v in collect_cfg.items()
          if k not in NON_DATA_KEYS and not (k in ADDED_KEYS and v == ADDED_KEYS[k])}
    fp["sac_steps"] = int(sac_steps)
    return fp


def sac_fingerprint(fp: dict[str, Any]) -> dict[str, Any]:
    """The part of a data fingerprint that determines a task's SAC checkpoints (no rollout-only keys)."""
    return {k: v for k, v in fp.items() if k not in ROLLOUT_ONLY_KEYS}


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
    libc = glibc()
    if libc is None or not hasattr(libc, "mallopt"):
        return
    m_trim_threshold, m_top_pad, m_mmap_threshold = -1, -2, -3
    libc.mallopt(m_mmap_threshold, 1 << 30)
    libc.mallopt(m_trim_threshold, 1 << 30)
    libc.mallopt(m_top_pad, 64 << 20)


def _say(line: str) -> None:
    """One line on stdout that does not break progress bars."""
    from tqdm.auto import tqdm

    tqdm.write(line, file=sys.stdout)


def settings_diff(old: dict[str, Any], new: dict[str, Any]) -> list[str]:
    """``["episodes: 4 -> 5", ...]``: the keys whose values differ between two fingerprints."""
    return [f"{k}: {old.get(k)!r} -> {new.get(k)!r}" for k in sorted(set(old) | set(new)) if old.get(k) != new.get(k)]


def _load_valid(path: Path, fp: dict[str, Any], task_params: dict[str, Any] | None = None,
                report: Callable[[str], None] = _say) -> TaskCheckpoints | None:
    """Reuse a checkpoint file only when it was made with the same data settings (and task parameters).

    A file that is unreadable (a :class:`DataError`), made with other settings or for other task
    parameters is dropped, and ``report`` says which and why; the task is then retrained (and the
    file overwritten). Any other exception is a bug and propagates.
    """
    from lpdt.envs.tasks_file import same_params

    if not path.is_file():
        return None
    try:
        ck = load_task_checkpoints(path)
    except DataError as e:
        report(f"dropping SAC checkpoint {path}: {e}; retraining this task")
        return None
    old = ck.meta.get("fingerprint")
    if old != fp:
        diff = settings_diff(old if isinstance(old, dict) else {}, fp)
        report(f"dropping SAC checkpoint {path}: made with other settings ({'; '.join(diff)}); retraining this task")
        return None
    made_for = ck.meta.get("task_params")
    if task_params is not None and made_for is not None and not same_params(made_for, task_params):
        report(f"dropping SAC checkpoint {path}: made for task parameters {made_for}, the family now has "
               f"{task_params}; retraining this task")
        return None
    return ck


def _train(cfg: Any, fam: Any, tasks: list[int], steps: int, fp: dict[str, Any],
           progress: Callable[[str, int], None] | None) -> None:
    """Train SAC for ``tasks`` and save one checkpoint file per task."""
    from lpdt.collect.sac_ensemble import train_ensemble
    from lpdt.collect.sac_sb3 import train_sb3
    from lpdt.utils import resolve_device

    c = cfg.collect
    # always kept (small), so adding the replay quality later needs no retraining; replay=all keeps every one
    # (an episode has at least one step, so ``steps`` bounds their count)
    keep = max(int(steps), 1) if c.replay == "all" else c.episodes
    meta = {"fingerprint": fp, "backend": c.backend, "family": fam.name}
    with matmul_precision(c.matmul_precision):
        if c.backend in ("ensemble", "multitask"):
            prog = None if progress is None else (lambda n: progress("sac", n * len(tasks)))
            seed = int(np.random.SeedSequence([c.seed, *tasks]).generate_state(1)[0] >> 1)
            if c.backend == "multitask":  # one job holds every task: let its updates use all the workers' cores
                torch.set_num_threads(max(1, c.workers))
            res = train_ensemble(fam, tasks, steps, c, seed, resolve_device(cfg.device), keep, prog,
                                 multitask=c.backend == "multitask")
            for i, t in enumerate(tasks):
                save_task_checkpoints(checkpoint_path(cfg.data_dir, fam.name, t), t, res.task_slice(i),
                                      res.episodes.get(t, []), res.low, res.high,
                                      {**meta, "train_seed": seed, "task_params": fam.task_params(t)})
        else:
            prog = None if progress is None else (lambda n: progress("sac", n))
            for t in tasks:
                seed = task_seed(c.seed, t, "train")
                res = train_sb3(fam, t, steps, c, seed, keep, prog)
                save_task_checkpoints(checkpoint_path(cfg.data_dir, fam.name, t), t, res.actor,
                                      res.episodes.get(t, []), res.low, res.high,
                                      {**meta, "train_seed": seed, "task_params": fam.task_params(t)})


def _roll(fam: Any, cks: dict[int, TaskCheckpoints], choice: dict[int, int], tasks: list[int], n: int,
          purpose: str, seed: int, envs: dict, deterministic: bool = False,
          noise_scale: float = 1.0, max_envs: int | None = None) -> dict[int, list[Episode]]:
    """``n`` episodes per task from the chosen checkpoint step of each task (at most ``max_envs`` envs open)."""
    if n <= 0 or not tasks:
        return {t: [] for t in tasks}
    pol = Policy.stack([cks[t].policy(choice[t]) for t in tasks])
    seeds = [task_seed(seed, t, purpose) for t in tasks]
    out = rollout(pol, fam, tasks, n, deterministic, seeds, envs, noise_scale=noise_scale, max_envs=max_envs)
    return dict(zip(tasks, out, strict=True))


# --------------------------------------------------------------------------- the stages of a job


def train_sac(cfg: Any, fam: Any, tasks: list[int], steps: int, fp: dict[str, Any], needed: dict[int, list[str]],
              progress: Callable[[str, int], None] | None = None) -> dict[int, TaskCheckpoints]:
    """Stage 1: every task's SAC checkpoints — valid files are reused, the other tasks are trained.

    A task is (re)trained when it has no valid checkpoint file, or when it needs the ``replay``
    quality and its file kept no training episodes. Reused files count as done in ``progress``.
    """
    path = {t: checkpoint_path(cfg.data_dir, fam.name, t) for t in tasks}
    fp = sac_fingerprint(fp)
    cks = {t: _load_valid(path[t], fp, fam.task_params(t)) for t in tasks}
    to_train = [t for t in tasks if cks[t] is None or ("replay" in needed.get(t, []) and not cks[t].episodes)]
    if progress is not None and len(to_train) < len(tasks):
        progress("sac", steps * (len(tasks) - len(to_train)))  # reused checkpoints count as done
    if to_train:
        _train(cfg, fam, to_train, steps, fp, progress)
        for t in to_train:
            cks[t] = load_task_checkpoints(path[t])
    return cks


def score_checkpoints(fam: Any, cks: dict[int, TaskCheckpoints], tasks: list[int], episodes: int, seed: int,
                      envs: dict[int, list[Any]], max_envs: int | None = None) -> dict[int, dict[int, float]]:
    """Stage 2: ``{task: {step: mean return}}`` of every checkpoint, from ``episodes`` deterministic episodes.

    All tasks that have a checkpoint at a step are rolled out together; a task's reset seeds are
    the same for each of its checkpoints (purpose ``eval``).
    """
    scores: dict[int, dict[int, float]] = {t: {} for t in tasks}
    for s in sorted({s for t in tasks for s in cks[t].steps}):
        rows = [t for t in tasks if s in cks[t].actor]
        eps = _roll(fam, cks, {t: s for t in rows}, rows, episodes, "eval", seed, envs, True, max_envs=max_envs)
        for t in rows:
            scores[t][s] = float(np.mean([e.ret for e in eps[t]]))
    return scores


FOLD_TASKS = 8
"""A job choosing checkpoints for more tasks than this reports one summary line, not one line per task (the
per-task choice is in the manifest: ``lpdt data info``)."""


def choose_medium_expert(scores: dict[int, dict[int, float]], medium_fraction: float,
                         report: Callable[[str], None] | None = _say) -> tuple[dict[int, int], dict[int, int]]:
    """Stage 3: ``(medium step, expert step)`` per task (:func:`choose_checkpoints`), reported per task.

    The line reads ``task 07: medium step 800 (-9.1), expert step 2000 (-5.2)`` (scores in brackets); past
    :data:`FOLD_TASKS` tasks one line sums them up (the range of the chosen scores and steps).
    """
    med, exp = {}, {}
    for t, by_step in scores.items():
        st = sorted(by_step)
        med[t], exp[t] = choose_checkpoints(st, [by_step[s] for s in st], medium_fraction)
    if report is None or not scores:
        return med, exp
    if len(scores) <= FOLD_TASKS:
        for t, by_step in scores.items():
            report(f"task {t:02d}: medium step {med[t]} ({by_step[med[t]]:.1f}), "
                   f"expert step {exp[t]} ({by_step[exp[t]]:.1f})")
        return med, exp
    ts = sorted(scores)
    e_sc, m_sc = [scores[t][exp[t]] for t in ts], [scores[t][med[t]] for t in ts]
    report(f"tasks {ts[0]:02d}-{ts[-1]:02d} ({len(ts)}): expert steps {min(exp.values())}-{max(exp.values())} "
           f"(scores {min(e_sc):.1f} to {max(e_sc):.1f}), medium steps {min(med.values())}-{max(med.values())} "
           f"(scores {min(m_sc):.1f} to {max(m_sc):.1f}); per task: lpdt data info")
    return med, exp


def roll_out(fam: Any, cks: dict[int, TaskCheckpoints], med: dict[int, int], exp: dict[int, int], tasks: list[int],
             needed: dict[int, list[str]], c: Any, envs: dict[int, list[Any]]) -> dict[str, dict[int, list[Episode]]]:
    """Stage 4: ``{quality: {task: episodes}}`` for the ``needed`` qualities and the prompt set.

    medium / expert / prompt: stochastic episodes of the chosen checkpoint (noise scaled by
    ``c.rollout_noise``); mixed: fresh episodes of both, interleaved by :func:`mixed_order`;
    replay: the last kept training episodes.
    """
    kw = {"noise_scale": float(c.rollout_noise), "max_envs": c.max_envs}
    want = {q: [t for t in tasks if q in needed.get(t, [])] for q in ("medium", "expert", "mixed", "replay", PROMPT)}
    n = c.episodes
    order = mixed_order(n, c.mixed_expert_share)
    n_exp = int(order.sum())
    got: dict[str, dict[int, list[Episode]]] = {
        "medium": _roll(fam, cks, med, want["medium"], n, "medium", c.seed, envs, **kw),
        "expert": _roll(fam, cks, exp, want["expert"], n, "expert", c.seed, envs, **kw),
        PROMPT: _roll(fam, cks, exp, want[PROMPT], c.prompt_episodes, PROMPT, c.seed, envs, **kw),
    }
    mix_m = _roll(fam, cks, med, want["mixed"], n - n_exp, "mixed-medium", c.seed, envs, **kw)
    mix_e = _roll(fam, cks, exp, want["mixed"], n_exp, "mixed-expert", c.seed, envs, **kw)
    got["mixed"] = {}
    for t in want["mixed"]:
        it_m, it_e = iter(mix_m[t]), iter(mix_e[t])
        got["mixed"][t] = [next(it_e) if is_e else next(it_m) for is_e in order]
    got["replay"] = {t: replay_episodes(cks[t].episodes, c.replay, n, task_seed(c.seed, t, "replay"))
                     for t in want["replay"]}
    return got


def replay_order(n: int, seed: int) -> np.ndarray:
    """The stored order of ``n`` training episodes under ``collect.replay=all``: a permutation seeded by
    ``seed`` (the task's), so that each ``train.ratio`` prefix is a uniform sample of the whole training run
    (nested: a smaller ratio's episodes are inside a larger one's)."""
    return np.random.default_rng(int(seed)).permutation(int(n))


def replay_episodes(episodes: Sequence[Episode], mode: str, n: int, seed: int) -> list[Episode]:
    """The ``replay`` dataset of one task from its kept training episodes (module docstring)."""
    if mode == "all":
        return [episodes[int(i)] for i in replay_order(len(episodes), seed)]
    return list(episodes[-n:])


def write_datasets(cfg: Any, fam: Any, tasks: list[int], cks: dict[int, TaskCheckpoints],
                   scores: dict[int, dict[int, float]], med: dict[int, int], exp: dict[int, int],
                   got: dict[str, dict[int, list[Episode]]], fp: dict[str, Any], steps: int,
                   progress: Callable[[str, int], None] | None = None) -> list[dict[str, Any]]:
    """Stage 5: one Minari dataset per (task, quality) in ``got``, with its provenance; one summary per task."""
    c = cfg.collect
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
                extra = {"source": "sac training episodes", "checkpoint_step": None, "replay": c.replay,
                         "order": "training" if c.replay == "last" else "seeded permutation",
                         "rollout_seed": task_seed(c.seed, t, "replay") if c.replay == "all" else None}
            elif q == "mixed":
                extra = {"checkpoint_step": [med[t], exp[t]], "expert_share": c.mixed_expert_share,
                         "rollout_seed": [task_seed(c.seed, t, "mixed-medium"), task_seed(c.seed, t, "mixed-expert")]}
            else:
                step = med[t] if q == "medium" else exp[t]
                extra = {"checkpoint_step": step, "checkpoint_score": scores[t][step],
                         "rollout_seed": task_seed(c.seed, t, q)}
            write_task_dataset(cfg.data_dir, fam, t, q, got[q][t],
                               {**base, **extra, "stochastic": q != "replay",
                                "rollout_noise": None if q == "replay" else c.rollout_noise})
            written.append(q)
            if progress is not None:
                progress("data", 1)
        summaries.append({"task_id": t, "medium_step": med[t], "expert_step": exp[t],
                          "medium_score": scores[t][med[t]], "expert_score": scores[t][exp[t]], "written": written})
    return summaries


def run_job(
    config: dict[str, Any],
    task_ids: Sequence[int],
    needed: dict[int, list[str]],
    progress: Callable[[str, int], None] | None = None,
) -> list[dict[str, Any]]:
    """Collect the ``needed`` datasets (qualities and/or ``prompt``) of ``task_ids``.

    ``config`` is ``lpdt.config.to_dict(cfg)``. The stages: :func:`train_sac` (checkpoint files
    made with the same data settings are reused, no retraining), :func:`score_checkpoints`,
    :func:`choose_medium_expert` (prints the choice per task), :func:`roll_out`,
    :func:`write_datasets`. ``progress(kind, n)`` reports ``("sac", env steps summed over
    tasks)`` and ``("data", datasets written)``. Executors (``lpdt.executors``) run
    :func:`worker_setup` first in pool and Ray workers. Returns one summary per task.
    """
    from lpdt.config import config_from_dict, to_dict
    from lpdt.envs import family_from_config

    cfg = config_from_dict(config)
    c = cfg.collect
    fam = family_from_config(cfg)
    tasks = [int(t) for t in task_ids]
    steps = int(c.sac_steps or fam.sac_steps)
    fp = fingerprint(to_dict(c), steps)
    cks = train_sac(cfg, fam, tasks, steps, fp, needed, progress)
    envs: dict[int, list[Any]] = {}
    try:
        scores = score_checkpoints(fam, cks, tasks, c.checkpoint_eval_episodes, c.seed, envs, c.max_envs)
        med, exp = choose_medium_expert(scores, c.medium_fraction)
        got = roll_out(fam, cks, med, exp, tasks, needed, c, envs)
    finally:
        for group in envs.values():
            for env in group:
                env.close()
    return write_datasets(cfg, fam, tasks, cks, scores, med, exp, got, fp, steps, progress)
