"""``collect(cfg)``: every task's behaviour data, resumable, on a pool, in-process or on Ray.

For each task (``collect.tasks`` or the whole family): train SAC, score the checkpoints,
choose medium/expert, roll out every quality plus the prompt set, write one Minari dataset
each (see :mod:`lpdt.collect.jobs` for the choices), then write the family's manifest.

Jobs: with backend ``sb3`` one job per task; with backend ``ensemble`` the tasks are trained
together, split into ``workers`` chunks (one chunk when ``executor=serial``); with backend
``multitask`` (one task-conditioned SAC) all tasks are one job. Executors:
``process`` (spawned local pool, one torch thread per worker), ``serial`` (this process),
``ray`` (``ray.remote``; needs ``pip install lpdt[ray]``).

Resume: a task whose wanted datasets all exist (complete: they are renamed into place only
when written) is skipped; a task with SAC checkpoints but missing datasets is only rolled
out again. Existing data made with different settings is an error, not silently mixed.

One collection per family folder at a time: ``collect`` holds an exclusive lock on
``<data_dir>/<family>/.collect.lock`` while it trains, rolls out and writes the manifest. A second
collection of the same folder (two sweeps started side by side, a sweep beside ``lpdt collect``)
waits for the first, then resumes from what it wrote: usually nothing is left to do.
"""

from __future__ import annotations

import contextlib
import shutil
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from lpdt.collect.jobs import fingerprint, run_job, settings_diff, worker_setup
from lpdt.config import Config, to_dict
from lpdt.data.references import REFERENCE_EPISODES, REFERENCE_SEEDS, reference_returns
from lpdt.data.storage import PROMPT, TMP_PREFIX, collect_command, dataset_info, family_dir, write_manifest
from lpdt.errors import ConfigError, DataError
from lpdt.executors import run_jobs
from lpdt.utils import exclusive_lock


def _validate(cfg: Config, fam: Any) -> list[int]:
    """Check the collection settings; returns the task ids to collect."""
    c = cfg.collect  # value ranges and choices are checked by the config itself (lpdt.config tables)
    if not c.qualities:
        raise ConfigError("collect.qualities is empty; choose some of medium, expert, mixed, replay")
    tasks = [int(t) for t in (c.tasks if c.tasks else fam.all_tasks)]
    for t in tasks:
        try:
            fam.check_task(t)
        except ValueError as e:
            raise ConfigError(f"collect.tasks: {e}") from None
    if c.overlap_updates and c.backend == "sb3":
        raise ConfigError("collect.overlap_updates=true needs collect.backend=ensemble or multitask (lpdt's own SAC "
                          "loop); Stable-Baselines3 runs its own")
    if c.task_frame:
        if c.backend != "multitask":
            raise ConfigError(f"collect.task_frame=true needs collect.backend=multitask (got {c.backend!r}): only the "
                              "task-conditioned SAC shares one network across the tasks' frames")
        if fam.sac_obs_map(tasks[0]) is None:
            raise ConfigError(f"collect.task_frame=true: {fam.name} defines no task frame (TaskFamily.sac_obs_map); "
                              "set collect.task_frame=false")
    return list(dict.fromkeys(tasks))


def _pending(cfg: Config, fam: Any, tasks: list[int], fp: dict[str, Any]) -> dict[int, list[str]]:
    """Datasets still missing per task; existing ones made with other settings are an error."""
    from lpdt.envs.tasks_file import same_params

    needed: dict[int, list[str]] = {}
    for t in tasks:
        missing = []
        for q in (*cfg.collect.qualities, PROMPT):
            info = dataset_info(cfg.data_dir, fam.name, t, q)
            if info is None:
                missing.append(q)
            elif "task_params" in info and not same_params(info["task_params"], fam.task_params(t)):
                raise DataError(
                    f"the {q} dataset of task {t} in {family_dir(cfg.data_dir, fam.name)} was collected for task "
                    f"parameters {info['task_params']}, but the family now has {fam.task_params(t)} (family_tasks="
                    f"{cfg.family_tasks!r}); delete that folder to re-collect, or use another data_dir=..."
                )
            elif info.get("fingerprint") != fp:
                old = info.get("fingerprint") or {}
                diff = settings_diff(old, fp)
                raise DataError(
                    f"the {q} dataset of task {t} in {family_dir(cfg.data_dir, fam.name)} was collected with other "
                    f"settings (differ: {'; '.join(diff) or 'unknown'}); to add to these data, collect with their "
                    f"settings: `{collect_command(fam.name, cfg.data_dir)}`; else use another data_dir=... (or "
                    "delete that folder to re-collect it with yours)"
                )
        if missing:
            needed[t] = missing
    return needed


LOCK_FILE = ".collect.lock"


@contextlib.contextmanager
def family_lock(fdir: Path) -> Iterator[None]:
    """Hold the exclusive collection lock of one family folder (:func:`lpdt.utils.exclusive_lock` on its
    ``.collect.lock``) for the block: the lock guards a whole pipeline (SAC checkpoints, datasets, the manifest),
    not one file. Blocks while another process holds it, after saying who holds it; an interrupted collection
    never leaves a stale lock. Where ``fcntl`` is missing (Windows) there is no lock: run one collection of a
    folder at a time there. On a shared network folder it locks only as far as that file system honours
    ``flock``.
    """
    def waiting(holder: str) -> None:
        print(f"another collection is writing {fdir} ({holder}); waiting for it to finish, then resuming "
              "from what it wrote", flush=True)

    fdir.mkdir(parents=True, exist_ok=True)
    with exclusive_lock(fdir / LOCK_FILE, wait=True, on_wait=waiting):
        yield


def collect(cfg: Config, progress: bool = True) -> Path:
    """Collect (or finish collecting) the datasets of ``cfg.family``; returns the family's data dir."""
    from lpdt.envs import family_from_config

    try:
        fam = family_from_config(cfg)
    except ValueError as e:
        raise ConfigError(str(e)) from None
    c = cfg.collect
    tasks = _validate(cfg, fam)
    steps = int(c.sac_steps or fam.sac_steps)
    paper = fam.sac_steps
    rel = "the paper's setting" if steps == paper else (
        f"FEWER than the paper's {paper}" if steps < paper else f"more than the paper's {paper}")
    print(f"collect {fam.name}: {len(tasks)} tasks, {steps} SAC steps per task ({rel}), backend {c.backend}, "
          f"executor {c.executor}", flush=True)
    fp = fingerprint(to_dict(c), steps)
    fdir = family_dir(cfg.data_dir, fam.name)
    with family_lock(fdir):  # what is pending is read under the lock: a collection that waited resumes
        return _collect_locked(cfg, fam, tasks, steps, fp, progress)


def _collect_locked(cfg: Config, fam: Any, tasks: list[int], steps: int, fp: dict[str, Any], progress: bool) -> Path:
    """The body of :func:`collect`, run while it holds the family folder's lock."""
    from tqdm.auto import tqdm

    c = cfg.collect
    needed = _pending(cfg, fam, tasks, fp)
    skipped = [t for t in tasks if t not in needed]
    if skipped:
        print(f"skipping {len(skipped)} finished task(s) {_ranges(skipped)} (delete their datasets to re-collect)",
              flush=True)
    fdir = family_dir(cfg.data_dir, fam.name)
    for junk in fdir.glob(f"{TMP_PREFIX}*") if fdir.is_dir() else []:
        if time.time() - junk.stat().st_mtime > 3600:  # left by a run interrupted mid-write (never read)
            shutil.rmtree(junk, ignore_errors=True)
    if needed:
        todo = sorted(needed)
        if c.backend in ("ensemble", "multitask"):
            # multitask: one network over every task, so one job
            n_chunks = 1 if c.executor == "serial" or c.backend == "multitask" else max(1, min(c.workers, len(todo)))
            chunks = [[int(t) for t in a] for a in np.array_split(np.array(todo), n_chunks) if len(a)]
        else:
            chunks = [[t] for t in todo]
        jobs = [(ch, {t: needed[t] for t in ch}) for ch in chunks]
        config = to_dict(cfg)
        if fam.tasks_file:  # workers (pool, Ray) may run elsewhere than this folder
            config["family_tasks"] = fam.tasks_file
        bar_sac = tqdm(total=steps * len(todo), desc="SAC env steps (all tasks)", unit="step",
                       disable=not progress, dynamic_ncols=True, smoothing=0.05)
        bar_data = tqdm(total=sum(len(v) for v in needed.values()), desc="datasets written", unit="ds",
                        disable=not progress, dynamic_ncols=True)

        def on_progress(kind: str, n: int) -> None:
            (bar_sac if kind == "sac" else bar_data).update(n)

        def on_result(i: int, _: Any) -> None:
            if c.executor == "ray":  # Ray tasks report when they finish, not as they go
                tasks, nd = jobs[i]
                on_progress("sac", steps * len(tasks))
                on_progress("data", sum(len(nd[t]) for t in tasks))

        try:
            results = run_jobs(run_job, [(config, ch, nd) for ch, nd in jobs], c.executor, c.workers,
                               on_progress=on_progress, on_result=on_result, initializer=worker_setup)
        finally:
            bar_sac.close()
            bar_data.close()
        warning = same_checkpoint_warning([s for res in results for s in res or []], needed, steps, c.checkpoint_every)
        if warning:
            print(f"warning: {warning}", file=sys.stderr, flush=True)
    path = write_manifest(cfg.data_dir, fam, to_dict(c), extra={"sac_steps": steps, "fingerprint": fp})
    if c.references and "expert" in c.qualities:  # normalised-score references (cached in the manifest)
        print(f"references of {len(tasks)} task(s): random policy {REFERENCE_EPISODES} episodes x "
              f"{len(REFERENCE_SEEDS)} seeds each (cached tasks are skipped), expert data mean return", flush=True)
        reference_returns(cfg.data_dir, fam, tasks)
    print(f"datasets of {fam.name} in {fdir} (manifest {path.name})", flush=True)
    return fdir


def same_checkpoint_warning(summaries: list[dict[str, Any]], needed: dict[int, list[str]], steps: int,
                            checkpoint_every: int) -> str | None:
    """The warning when tasks' medium and expert data were rolled out of the same SAC checkpoint (a budget
    too small for a learning curve: ``collect.sac_steps`` of only a checkpoint or two); None otherwise."""
    same = sorted(s["task_id"] for s in summaries if s.get("medium_step") == s.get("expert_step")
                  and any(q in ("medium", "mixed") for q in needed.get(s["task_id"], [])))
    if not same:
        return None
    n_ck = -(-int(steps) // int(checkpoint_every))
    return (f"the medium and expert data of {len(same)} task(s) ({_ranges(same)}) come from the same SAC checkpoint "
            f"(collect.sac_steps={steps} saves {n_ck} checkpoint(s), one every collect.checkpoint_every="
            f"{checkpoint_every}): they are one policy's data; raise collect.sac_steps (or lower "
            "collect.checkpoint_every) for a medium policy apart from the expert")


def _ranges(ids: list[int]) -> str:
    """``[0, 1, 2, 5]`` -> ``"0-2, 5"``."""
    out, start, prev = [], None, None
    for t in sorted(ids) + [None]:
        if start is None:
            start = prev = t
        elif t is not None and t == prev + 1:
            prev = t
        else:
            out.append(f"{start}" if start == prev else f"{start}-{prev}")
            start = prev = t
    return ", ".join(out)
