"""Evaluate a trained run on its family's unseen tasks, over several seeds (docs/design.md, §5).

Per seed and test task: one prompt — a random episode of the task's expert
prompt set, a random K*-step window of it, with that episode's returns-to-go —
then ``episodes`` episodes conditioned on the family's target return. A run's
score for a seed is the mean return over test tasks; results are saved as
``runs/<name>/eval/<label>.json``. The run's learner (``model.variant``, ``lpdt/learners/``) chooses
the prompts and makes the policy (``eval/policies.py`` for the sequence models). With
``eval.prompt=select`` each task's prompt is instead the best of several candidates by online
return (``eval/prompt_selection.py``); the label
is then ``<checkpoint>_select`` and the result reports ``online_episodes_used``. Meta-DT runs
(``model.variant=metadt``) take their prompt from ``methods/metadt/policy.py`` (the world model's complementary
window; ``eval.metadt_prompt_source=own``: from their own prompt-free rollouts, label ``<checkpoint>_own``).

The result also carries, for ``lpdt report``: ``references`` — the test tasks' random-policy and
expert-data returns (:func:`lpdt.data.references.reference_returns`, ``{"random": {task: float},
"expert": {task: float}}``; None with a ``references_note`` when the data cannot give them), so
normalised scores need only the eval file; and ``timing`` — the wall time of each seed's batched
rollout (``rollout_s``, one trajectory per task × episode, prompt selection excluded), the batch
size, the device and whether the exact fast path ran (``fast``, ``eval.fast``); and ``prompt_digest`` —
:func:`lpdt.data.storage.episodes_digest` of the test tasks' prompt sets it drew from (run.json's
``data_digests`` are the training data's), so the report can tell runs evaluated on prompts collected again.
"""

from __future__ import annotations

import hashlib
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import torch
from tqdm.auto import tqdm

from lpdt.config import Config, EvalConfig, ModelConfig, replace, to_dict
from lpdt.data.arrays import StateNorm
from lpdt.data.references import reference_returns
from lpdt.data.storage import check_task_params, episodes_digest, load_episodes, load_prompts
from lpdt.envs import family_from_config, get_family
from lpdt.envs.base import TaskFamily
from lpdt.envs.rollout import Policy, RandomPolicy, run_batched
from lpdt.envs.tasks_file import first_mismatch
from lpdt.errors import ConfigError, DataError
from lpdt.learners import get_learner
from lpdt.runs import RunInfo, load_run
from lpdt.runs.checkpoint import find_checkpoint
from lpdt.utils import atomic_write_json, device_name, resolve_device

if TYPE_CHECKING:
    from lpdt.eval.video import EpisodeRecorder


def evaluate_run(
    run_dir: str | Path, ecfg: EvalConfig | None = None, data_dir: str | None = None,
    device: str = "auto", tasks: list[int] | None = None, save: bool = True, video: str | Path | None = None,
    progress: bool = False,
) -> dict[str, Any]:
    """Evaluate checkpoint ``ecfg.checkpoint`` of a run; returns (and saves) the results.

    ``video``: a folder for one GIF per test task of the first seed's first episode
    (:mod:`lpdt.eval.video`); the result's ``video`` lists the files, or ``video_note`` says why none.
    """
    run_dir = Path(run_dir)
    dev = resolve_device(device)
    model, cfg, info = load_run(run_dir, ecfg.checkpoint if ecfg else "last", device=str(dev))
    ecfg = ecfg or cfg.eval
    # another protocol than the run's own, bound for the run's own file: its own file instead (a select or own-
    # episode evaluation already has its own: <checkpoint>_select / _own)
    diffs = settings_differences(cfg.eval, ecfg) if result_label(cfg, ecfg) == result_label(cfg, replace(
        cfg.eval, checkpoint=ecfg.checkpoint)) else []
    if diffs and not ecfg.label:
        ecfg = replace(ecfg, label=settings_label(diffs))
        if save:
            print(f"note: evaluation settings differ from the run's own ({'; '.join(diffs)}): results go to "
                  f"eval/{result_label(cfg, ecfg)}.json; the run's own evaluation is left as it was", file=sys.stderr,
                  flush=True)
    recorder = None
    if video is not None:
        from lpdt.eval.video import EpisodeRecorder

        recorder = EpisodeRecorder(family_from_config(cfg), video)
    result = evaluate_model(model, cfg, info, ecfg, data_dir, dev, tasks, run_label=str(run_dir), recorder=recorder,
                            progress=progress)
    if recorder is not None:
        written = recorder.finish()
        result["video"] = [str(p) for p in written]
        if recorder.error:
            result["video_note"] = recorder.error
    result = {"run": run_dir.name, "step": checkpoint_step_of(run_dir, ecfg.checkpoint), **result}
    try:  # the test tasks' reference returns, so the report normalises from the eval file alone
        result["references"] = reference_returns(data_dir or cfg.data_dir, family_from_config(cfg), result["tasks"])
    except DataError as e:  # e.g. no expert data collected: the report says the run has no normalised score
        result.update(references=None, references_note=str(e))
    if save:
        atomic_write_json(run_dir / "eval" / f"{result_label(cfg, ecfg)}.json", result)
    return result


SETTINGS_IGNORED = ("label", "checkpoint", "vector_env", "fast", "curve_episodes", "steps")
"""Evaluation options that do not change what an evaluation measures (where it is filed, how its envs are stepped,
exact shortcuts, the training curves' episodes): a run evaluated with others than its own goes to its own file."""


def settings_differences(own: EvalConfig, ecfg: EvalConfig) -> list[str]:
    """``["episodes: 20 -> 1", ...]``: where ``ecfg`` measures differently from the run's own ``eval`` section."""
    a, b = to_dict(own), to_dict(ecfg)
    return [f"{k}: {_show(a[k])} -> {_show(b[k])}" for k in a if k not in SETTINGS_IGNORED and a[k] != b.get(k)]


def _show(v: Any) -> str:
    return "[" + ",".join(map(str, v)) + "]" if isinstance(v, (list, tuple)) else str(v)


def settings_label(diffs: list[str]) -> str:
    """An ``eval.label`` naming the differing settings (``episodes1-seeds3``; a hash of them when that is long)."""
    parts = []
    for d in diffs:
        key, _, change = d.partition(": ")
        new = change.split(" -> ", 1)[1]
        parts.append(key.split("_")[-1] + "".join(ch if ch.isalnum() or ch == "." else "." for ch in new).strip("."))
    label = "-".join(parts)
    if len(label) > 40:
        label = "settings-" + hashlib.sha256("|".join(diffs).encode()).hexdigest()[:8]
    return label


def checkpoint_step_of(run_dir: Path, checkpoint: str | int) -> int | None:
    """The training step of the checkpoint an evaluation read (None where the run has no such folder name)."""
    try:
        return int(find_checkpoint(run_dir, checkpoint).name.removeprefix("step_"))
    except (DataError, ValueError):
        return None


def result_label(cfg: Config, ecfg: EvalConfig) -> str:
    """The name (without ``.json``) of an evaluation's file under ``runs/<name>/eval/``: the run's learner's
    :meth:`~lpdt.learners.base.Learner.result_label` (``<checkpoint>[_select|_own][_<eval.label>]``)."""
    return get_learner(cfg).result_label(cfg, ecfg)


def step_labels(cfg: Config) -> dict[int, str]:
    """``eval.steps`` -> the name of each step's eval file (``2000`` for ``eval/2000.json``)."""
    return {int(s): result_label(cfg, replace(cfg.eval, checkpoint=str(s))) for s in cfg.eval.steps}


def evaluate_steps(run_dir: str | Path, cfg: Config, device: str = "auto") -> list[dict[str, Any]]:
    """Evaluate each checkpoint of ``cfg.eval.steps`` not yet evaluated (``eval/<step>.json``) with the run's own
    settings; returns the new results (return against training budget)."""
    out = []
    for step, label in step_labels(cfg).items():
        if not (Path(run_dir) / "eval" / f"{label}.json").is_file():
            out.append(evaluate_run(run_dir, replace(cfg.eval, checkpoint=str(step)), device=device))
    return out


def eval_tasks(fam: TaskFamily, cfg: Config, ecfg: EvalConfig) -> list[int]:
    """The tasks ``ecfg.tasks`` names: the family's test tasks, or the training tasks this run held out
    (``train.holdout``; ConfigError for a run that held none out)."""
    if ecfg.tasks == "test":
        return list(fam.test_tasks)
    if cfg.train.holdout <= 0:
        raise ConfigError("eval.tasks=holdout evaluates on the training tasks a run held out of training, but this "
                          "run held none out (train.holdout=0); use eval.tasks=test, or train with train.holdout=N")
    return fam.holdout_tasks(cfg.train.holdout)


def evaluate_model(
    model: torch.nn.Module, cfg: Config, info: RunInfo, ecfg: EvalConfig, data_dir: str | None = None,
    device: torch.device | str = "cpu", tasks: list[int] | None = None, run_label: str = "this run",
    wrap_policy: Callable[[Policy], Policy] | None = None, recorder: EpisodeRecorder | None = None,
    progress: bool = False,
) -> dict[str, Any]:
    """Evaluate a model in memory (eval mode is the caller's business) under ``ecfg``; nothing is saved.

    Used by :func:`evaluate_run` and by the training loop's ``train.eval_every`` curves.
    ``wrap_policy``, if given, wraps each seed's evaluated policy (not the prompt-selection
    candidates) before its rollout, e.g. to record what it sees (``benchmarks/dt_tracking.py``); a
    wrapper that passes ``act``/``observe`` through leaves every return unchanged. ``recorder``
    (:mod:`lpdt.eval.video`) records episode 0 of every task on the first seed. ``progress``: a bar over the
    evaluation's steps (every seed's episode steps, all envs at once) with its rate and time left, on stderr.
    """
    dev = torch.device(device)
    fam = family_from_config(cfg)
    bad = first_mismatch(info.task_params, fam)
    if bad is not None:
        raise DataError(
            f"run {run_label} was trained for other task parameters than family {fam.name!r} now has (task {bad[0]}: "
            f"run {bad[1]}, family {bad[2]}); its task file was {info.tasks_file or 'none (seeded tasks)'} — restore "
            "that file, or retrain"
        )
    tasks = list(tasks if tasks is not None else eval_tasks(fam, cfg, ecfg))
    check_task_params(data_dir or cfg.data_dir, fam, tasks)
    prompts = load_prompts(data_dir or cfg.data_dir, fam, tasks)
    norm = StateNorm.from_dict(info.norm)
    learner = get_learner(cfg)
    if ecfg.prompt == "select" and not learner.prompted:
        raise ConfigError(f"eval.prompt=select chooses among K*-step prompts, but {cfg.model.variant} conditions on "
                          "no prompt window; use eval.prompt=random")
    task_targets: dict[int, float] | None = None
    if ecfg.target == "dataset_max":  # Meta-DT's: each test task's best offline return
        task_targets = dataset_max_returns(data_dir or cfg.data_dir, fam, cfg.train.quality, tasks)
        target: float | np.ndarray = np.array([task_targets[t] for t in tasks], np.float32)  # [n_tasks]
    else:
        target = float(fam.eval_target if ecfg.target is None else ecfg.target)

    def policy(env_prompts: list[dict[str, np.ndarray]]) -> Policy:
        """The policy over ``env_prompts`` (tasks × episodes, in task order, or any multiple of the tasks)."""
        tgt = target if np.ndim(target) == 0 else np.repeat(target, len(env_prompts) // len(tasks))  # [n_envs]
        return learner.make_policy(model, cfg.model, ecfg, env_prompts, norm, info.rtg_scale, tgt,
                                   fam.max_episode_steps, fam.act_dim, dev)

    per_seed = []
    bar = tqdm(total=len(ecfg.seeds) * fam.max_episode_steps, desc=f"eval {len(tasks)} tasks x {ecfg.episodes}",
               unit="step", disable=not progress, dynamic_ncols=True)
    for seed in ecfg.seeds:
        rng = np.random.default_rng(seed)
        chosen = learner.test_prompts(model, cfg, ecfg, fam, prompts, tasks, rng, seed, norm, info, target, dev,
                                      policy)
        env_prompts = chosen.env_prompts or [chosen.windows[t] for t in tasks for _ in range(ecfg.episodes)]
        pol = policy(env_prompts)
        fast = learner.supports_fast(pol)
        if wrap_policy is not None:
            pol = wrap_policy(pol)
        tic = time.perf_counter()
        done = bar.n
        res = run_batched(fam, tasks, ecfg.episodes, pol, seed, vector_env=ecfg.vector_env,
                          recorder=recorder if seed == ecfg.seeds[0] else None, on_step=lambda: bar.update(1))
        bar.update(done + fam.max_episode_steps - bar.n)  # an early end of every episode: the seed is done
        entry = {"seed": seed, "score": res.score, "per_task": res.per_task(),
                 "online_episodes_used": chosen.online_episodes, "rollout_s": time.perf_counter() - tic, "fast": fast}
        if chosen.prompt_s is not None:
            entry["prompt_s"] = chosen.prompt_s
        entry.update(chosen.extra)
        per_seed.append(entry)
    bar.close()
    scores = [s["score"] for s in per_seed]
    result = {
        "family": fam.name, "tasks": tasks, "target": "dataset_max" if task_targets is not None else target,
        **({"targets": {str(t): v for t, v in task_targets.items()}} if task_targets is not None else {}),
        "episodes": ecfg.episodes, "checkpoint": str(ecfg.checkpoint),
        "train_seed": cfg.train.seed, "quality": cfg.train.quality, "ratio": cfg.train.ratio,
        "variant": cfg.model.variant, "prompt": ecfg.prompt,
        **({"task_set": "holdout", "holdout": cfg.train.holdout} if ecfg.tasks == "holdout" else {}),
        **({"method": cfg.method} if cfg.method else {}),
        "seeds": per_seed, "mean": float(np.mean(scores)), "std": float(np.std(scores)),
        "prompt_digest": episodes_digest(prompts),  # the test tasks' prompt sets drawn from (cf. run.json's data)
        # selection budget: online episodes spent before the evaluation, over all seeds and per task and seed
        "online_episodes_used": int(sum(s["online_episodes_used"] for s in per_seed)),
        "online_episodes_per_task": ecfg.select_candidates * ecfg.select_episodes if ecfg.prompt == "select" else 0,
    }
    result["timing"] = {"rollout_s": [s["rollout_s"] for s in per_seed], "batch": len(tasks) * ecfg.episodes,
                        "device": device_name(dev), "fast": all([s.pop("fast") for s in per_seed])}
    extras = learner.result_extras(cfg, ecfg, per_seed)
    result["timing"].update(extras.pop("timing", {}))
    result.update(extras)
    if ecfg.prompt == "select":
        result.update(select_candidates=ecfg.select_candidates, select_episodes=ecfg.select_episodes)
    return result


def random_reference(
    family: str | TaskFamily, episodes: int, seeds: tuple[int, ...], tasks: list[int] | None = None
) -> dict[str, Any]:
    """Score of a uniform random policy on the test tasks (same protocol as a run)."""
    fam = get_family(family) if isinstance(family, str) else family
    tasks = list(tasks if tasks is not None else fam.test_tasks)
    low, high = fam.action_bounds()
    scores = [run_batched(fam, tasks, episodes, RandomPolicy(low, high, s), s).score for s in seeds]
    return {"mean": float(np.mean(scores)), "std": float(np.std(scores)), "seeds": list(seeds)}


def dataset_max_returns(data_dir: str, fam: TaskFamily, quality: str, tasks: list[int]) -> dict[int, float]:
    """Each task's highest episode return in its offline data of ``quality`` (all of it, whatever the
    training ratio): Meta-DT's evaluation target (``task_info[...]['return_scale'][1]``). The dataset's
    record keeps it (``max_return``) for collections made since; older ones are read once."""
    from lpdt.data.storage import dataset_info

    out = {}
    for t in tasks:
        info = dataset_info(data_dir, fam.name, t, quality)
        if info is not None and "max_return" in info:
            out[t] = float(info["max_return"])
        else:
            out[t] = float(max(e.rewards.sum() for e in load_episodes(data_dir, fam, quality, [t])[t]))
    return out


def behaviour_reference(data_dir: str, family: str | TaskFamily, quality: str,
                        tasks: list[int] | None = None) -> dict[str, Any]:
    """Mean episode return of the behaviour data itself on the given (default: test) tasks."""
    fam = get_family(family) if isinstance(family, str) else family
    tasks = list(tasks if tasks is not None else fam.test_tasks)
    eps = load_episodes(data_dir, fam, quality, tasks)
    per_task = {t: float(np.mean([e.rewards.sum() for e in eps[t]])) for t in tasks}
    vals = list(per_task.values())
    return {"mean": float(np.mean(vals)), "std": float(np.std(vals)), "per_task": per_task, "quality": quality}


def make_policy(
    model: torch.nn.Module, mcfg: ModelConfig, ecfg: EvalConfig, prompts: list[dict[str, np.ndarray]],
    norm: StateNorm, rtg_scale: float, target: float | np.ndarray, max_steps: int, act_dim: int,
    device: torch.device | str = "cpu",
) -> Policy:
    """The evaluation policy of ``mcfg.variant`` for envs prompted by ``prompts``: its learner's
    (an unknown variant is a ConfigError, never a silent fallback).

    ``ecfg.fast`` (default) picks the KV-cached twin of each sequence model's policy (the DT family's
    ``fast.py``, same actions).
    """
    return get_learner(mcfg).make_policy(model, mcfg, ecfg, prompts, norm, rtg_scale, target, max_steps, act_dim,
                                         device)
