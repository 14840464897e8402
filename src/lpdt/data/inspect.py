"""``lpdt data info`` and ``lpdt data verify``: what a data folder holds, and whether it is intact.

Both read only the manifest and the datasets' HDF5 files (with h5py, no env), and never modify anything.
Per task, ``data info`` adds what the family's own measure of a task is: Cheetah-vel's mean |v − v*|,
Ant-dir's mean velocity along the goal direction (:mod:`lpdt.envs.ant_reward`, no MuJoCo; Cheetah-vel's
formula is the env module's, which imports it), Meta-World's success rate (stored with the dataset when it
was collected).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from lpdt.data.layout import (
    DATA_FILE,
    MANIFEST_FILE,
    META_FILE,
    PROMPT,
    QUALITIES,
    collect_command,
    family_dir,
    minari_root,
)
from lpdt.errors import DataError

RATIOS = (1.0, 0.5, 0.1, 0.05, 0.01)
"""The paper's ratio subsets (docs/design.md, §4); ``data info`` shows their sizes."""


def find_families(data_dir: str | Path) -> list[str]:
    """Names of the families with a manifest directly under ``data_dir`` (sorted)."""
    root = Path(data_dir)
    names = []
    for m in sorted(root.glob(f"*/{MANIFEST_FILE}")) if root.is_dir() else []:
        try:
            name = json.loads(m.read_text())["family"]["name"]
        except (OSError, ValueError, KeyError, TypeError):
            name = m.parent.name  # unreadable manifest: verify reports it
        names.append(str(name))
    return sorted(set(names))


def _read_manifest(data_dir: str | Path, family_name: str) -> dict[str, Any]:
    from lpdt.data.storage import read_manifest

    return read_manifest(data_dir, family_name)


def episode_returns(file: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """``(returns [n_episodes] float64, lengths [n_episodes] int)`` of a Minari HDF5 file (rewards only)."""
    import h5py

    rets, lens = [], []
    with h5py.File(file, "r") as f:
        names = sorted((k for k in f if k.startswith("episode_")), key=lambda k: int(k.split("_")[1]))
        for k in names:
            r = np.asarray(f[k]["rewards"], np.float64)  # [T]
            rets.append(float(r.sum()))
            lens.append(int(r.shape[0]))
    return np.asarray(rets, np.float64), np.asarray(lens, np.int64)


def velocity_errors(file: str | Path, target: float) -> np.ndarray:
    """Cheetah-vel: mean |v − v*| of each episode of a Minari HDF5 file (from the stored observations).

    Minari keeps ``T + 1`` observations per episode (the last one after the final action), which
    is what :func:`lpdt.envs.cheetah.velocity_error` needs.
    """
    import h5py

    from lpdt.envs.cheetah import velocity_error

    out = []
    with h5py.File(file, "r") as f:
        for k in sorted((k for k in f if k.startswith("episode_")), key=lambda k: int(k.split("_")[1])):
            obs = np.asarray(f[k]["observations"], np.float64)  # [T + 1, 20]
            out.append(velocity_error(obs[:-1], obs[-1], target))
    return np.asarray(out, np.float64)


def goal_velocities(file: str | Path) -> np.ndarray:
    """Ant-dir: each episode's mean velocity along its goal direction (m/s), from the stored rewards and
    actions (:func:`lpdt.envs.ant_reward.goal_velocity`)."""
    import h5py

    from lpdt.envs.ant_reward import goal_velocity

    out = []
    with h5py.File(file, "r") as f:
        for k in sorted((k for k in f if k.startswith("episode_")), key=lambda k: int(k.split("_")[1])):
            out.append(float(goal_velocity(np.asarray(f[k]["rewards"]), np.asarray(f[k]["actions"])).mean()))
    return np.asarray(out, np.float64)


def family_summary(data_dir: str | Path, family_name: str) -> dict[str, Any]:
    """Everything ``lpdt data info`` shows of one family, as plain JSON types (see module docstring)."""
    from lpdt.data.storage import ratio_count

    m = _read_manifest(data_dir, family_name)
    fdir = family_dir(data_dir, family_name)
    fam = m.get("family") or {}
    train, test = set((m.get("splits") or {}).get("train", [])), set((m.get("splits") or {}).get("test", []))
    qualities: dict[str, Any] = {}
    checkpoints: dict[str, dict[str, Any]] = {}
    for info in sorted((m.get("datasets") or {}).values(), key=lambda i: (str(i.get("quality")), int(i["task_id"]))):
        q, t = str(info.get("quality")), int(info["task_id"])
        file = fdir / info["path"]
        try:
            rets, lens = episode_returns(file)
        except (OSError, KeyError, ValueError) as e:
            raise DataError(f"cannot read {file} ({e}); run `lpdt data verify data_dir={data_dir}` to list the "
                            "broken datasets") from None
        split = "train+test" if t in train and t in test else "train" if t in train else "test" if t in test else "-"
        row = {"split": split, "episodes": int(len(rets)), "steps": int(lens.sum()),
               "return_mean": float(rets.mean()) if len(rets) else None,
               "return_min": float(rets.min()) if len(rets) else None,
               "return_max": float(rets.max()) if len(rets) else None,
               "ratio_episodes": {str(r): ratio_count(len(rets), r) for r in RATIOS} if len(rets) else {}}
        target = (info.get("task_params") or {}).get("velocity")
        if fam.get("name", family_name) == "cheetah_vel" and target is not None and len(rets):
            row["velocity_error"] = float(velocity_errors(file, float(target)).mean())  # mean |v - v*|, m/s
        if fam.get("name", family_name) == "ant_dir" and len(rets):
            row["goal_velocity"] = float(goal_velocities(file).mean())  # along the goal direction, m/s
        if info.get("success_rate") is not None:  # Meta-World: episodes with info["success"] at some step
            row["success_rate"] = float(info["success_rate"])
        for k in ("checkpoint_step", "checkpoint_score", "source", "source_file"):
            if info.get(k) is not None:
                row[k] = info[k]
        qd = qualities.setdefault(q, {"tasks": [], "episodes": 0, "steps": 0, "per_task": {}})
        qd["tasks"].append(t)
        qd["episodes"] += row["episodes"]
        qd["steps"] += row["steps"]
        qd["per_task"][str(t)] = row
        if q in ("medium", "expert") and info.get("checkpoint_step") is not None:
            ck = checkpoints.setdefault(str(t), {})
            ck[f"{q}_step"] = info["checkpoint_step"]
            ck[f"{q}_score"] = info.get("checkpoint_score")
            if info.get("checkpoint_scores"):
                ck["all_scores"] = info["checkpoint_scores"]
    order = {q: i for i, q in enumerate((*QUALITIES, PROMPT))}
    refs = m.get("references")
    return {
        "family": fam.get("name", family_name), "dir": str(fdir),
        "obs_dim": fam.get("obs_dim"), "act_dim": fam.get("act_dim"), "max_episode_steps": fam.get("max_episode_steps"),
        "splits": {"train": sorted(train), "test": sorted(test)},
        "tasks_file": fam.get("tasks_file"),
        "qualities": dict(sorted(qualities.items(), key=lambda kv: order.get(kv[0], 99))),
        "checkpoints": dict(sorted(checkpoints.items(), key=lambda kv: int(kv[0]))),
        "references": refs,
        "provenance": {k: m.get(k) for k in ("collect", "code", "created", "sac_steps", "imports") if k in m},
    }


PER_TASK_COLUMNS = (("velocity_error", "|v-v*|", ".3f"), ("goal_velocity", "v_goal", ".3f"),
                    ("success_rate", "success", ".2f"))
"""The family-specific per-task columns of ``data info``: (key, header, format)."""


def _num(x: Any, fmt: str = ".2f") -> str:
    return "-" if x is None else format(float(x), fmt)


def format_summary(s: dict[str, Any]) -> str:
    """Human-readable text of :func:`family_summary`."""
    lines = [f"family {s['family']}  ({s['dir']})",
             f"  obs {s['obs_dim']}  act {s['act_dim']}  steps {s['max_episode_steps']}  "
             f"train tasks {len(s['splits']['train'])}  test tasks {len(s['splits']['test'])}"]
    if s.get("tasks_file"):
        lines.append(f"  task parameters from {s['tasks_file'].get('path')}")
    refs = s.get("references") or {}
    for q, qd in s["qualities"].items():
        lines.append(f"  {q}: {len(qd['tasks'])} tasks, {qd['episodes']} episodes, {qd['steps']} steps")
        sizes = {r: sorted({row["ratio_episodes"].get(str(r)) for row in qd["per_task"].values()}) for r in RATIOS}
        lines.append("    ratio subsets (episodes per task): " + ", ".join(
            f"{r}: {v[0] if len(v) == 1 else f'{v[0]}-{v[-1]}'}" for r, v in sizes.items() if v and v[0] is not None))
        extra = [(k, head, f) for k, head, f in PER_TASK_COLUMNS if any(k in row for row in qd["per_task"].values())]
        lines.append(f"    {'task':>5} {'split':>6} {'eps':>5} {'steps':>7} {'mean':>10} {'min':>10} {'max':>10}"
                     + "".join(f" {head:>7}" for _, head, _ in extra)
                     + ("  reference random / expert" if q == "expert" and refs else ""))
        for t, row in qd["per_task"].items():
            ref = ""
            if q == "expert" and t in (refs.get("random") or {}):
                ref = f"  {_num(refs['random'][t])} / {_num((refs.get('expert') or {}).get(t))}"
            lines.append(f"    {t:>5} {row['split']:>6} {row['episodes']:>5} {row['steps']:>7} "
                         f"{_num(row['return_mean']):>10} {_num(row['return_min']):>10} {_num(row['return_max']):>10}"
                         + "".join(f" {_num(row.get(k), f):>7}" for k, _, f in extra) + ref)
    if s["checkpoints"]:
        lines.append("  SAC checkpoints chosen (step: score):")
        for t, ck in s["checkpoints"].items():
            parts = [f"{q} {ck[f'{q}_step']}: {_num(ck.get(f'{q}_score'))}" for q in ("medium", "expert")
                     if f"{q}_step" in ck]
            lines.append(f"    task {t:>3}  " + "   ".join(parts))
    if refs:
        p = refs.get("protocol") or {}
        lines.append(f"  references: random = uniform policy, {p.get('random_episodes')} episodes x seeds "
                     f"{p.get('random_seeds')}; expert = mean return of the {p.get('expert_quality')} data")
    else:
        lines.append("  references: none (made at collection / import when expert data exists)")
    prov = s["provenance"]
    code = prov.get("code") or {}
    lines.append(f"  provenance: created {prov.get('created', '?')}, lpdt {code.get('lpdt', '?')} "
                 f"git {code.get('git_commit', 'unknown')}" + (f", {prov['sac_steps']} SAC steps per task"
                                                                if prov.get("sac_steps") else ""))
    if prov.get("collect"):
        lines.append(f"    collection config: {json.dumps(prov['collect'], sort_keys=True)}")
    for imp in prov.get("imports") or []:
        lines.append(f"    imported: {json.dumps(imp, sort_keys=True)}")
    return "\n".join(lines)


def _shape_problems(file: Path, info: dict[str, Any], obs_dim: int | None, act_dim: int | None) -> list[str]:
    """What is wrong with the arrays of one HDF5 file against its record (episodes, steps, dims)."""
    import h5py

    out = []
    with h5py.File(file, "r") as f:
        names = [k for k in f if k.startswith("episode_")]
        if len(names) != int(info.get("n_episodes", len(names))):
            out.append(f"{len(names)} episodes, the manifest says {info['n_episodes']}")
        steps = 0
        for k in sorted(names, key=lambda k: int(k.split("_")[1])):
            g = f[k]
            o, a, r = g["observations"].shape, g["actions"].shape, g["rewards"].shape
            n = r[0] if r else 0
            steps += n
            if (len(o) != 2 or o[0] != n + 1 or (obs_dim is not None and o[1] != obs_dim) or len(a) != 2
                    or a[0] != n or (act_dim is not None and a[1] != act_dim) or len(r) != 1):
                out.append(f"{k} has observations {o}, actions {a}, rewards {r}; needs [T+1, {obs_dim}], "
                           f"[T, {act_dim}], [T]")
                break
        if "n_steps" in info and steps != int(info["n_steps"]):
            out.append(f"{steps} steps, the manifest says {info['n_steps']}")
    return out


def verify_family(data_dir: str | Path, family_name: str) -> tuple[int, list[str]]:
    """``(datasets checked, problems)``: one line per missing, corrupt or mis-shaped dataset; changes nothing.

    Checks every dataset of the manifest against its sha256 (:func:`lpdt.data.storage.checksum_problems`),
    the dataset's own record, and the shapes (episodes, steps, obs/act dims of the family).
    Complete datasets on disk that the manifest does not list are reported too.
    """
    from lpdt.data.storage import _scan, checksum_problems

    try:
        m = _read_manifest(data_dir, family_name)
        bad = dict(checksum_problems(data_dir, family_name))
    except DataError as e:
        return 0, [f"{family_name}: {e}"]
    fam = m.get("family") or {}
    fdir = family_dir(data_dir, family_name)
    fix = (f"delete its folder under {minari_root(data_dir, family_name)} and re-make it: "
           f"`{collect_command(family_name, data_dir)}` (or re-import it)")
    problems = []
    datasets = m.get("datasets") or {}
    for ds_id, info in datasets.items():
        if ds_id in bad:
            problems.append(f"{family_name}: {ds_id}: {bad[ds_id]} ({fdir / info['path']}); {fix}")
            continue
        own = (fdir / info["path"]).parent
        try:
            rec = json.loads((own / META_FILE).read_text())["lpdt"]
            if rec.get("sha256") != info["sha256"]:
                problems.append(f"{family_name}: {ds_id}: its metadata.json records another sha256 than the "
                                f"manifest; {fix}")
                continue
            shape = _shape_problems(own / DATA_FILE, info, fam.get("obs_dim"), fam.get("act_dim"))
        except (OSError, ValueError, KeyError, TypeError) as e:
            problems.append(f"{family_name}: {ds_id}: unreadable ({e}); {fix}")
            continue
        problems += [f"{family_name}: {ds_id}: {p}; {fix}" for p in shape]
    try:
        on_disk = _scan(data_dir, family_name)
    except DataError as e:
        problems.append(f"{family_name}: {e}")
        on_disk = {}
    for ds_id in sorted(set(on_disk) - set(datasets)):
        problems.append(f"{family_name}: {ds_id}: on disk but not in the manifest; rebuild it by re-running the "
                        "collection or import (finished tasks are skipped)")
    return len(datasets), problems


def family_dirs_without_manifest(data_dir: str | Path) -> list[str]:
    """Folders under ``data_dir`` that hold lpdt datasets (``minari/``) but no manifest."""
    root = Path(data_dir)
    if not root.is_dir():
        return []
    return sorted(d.name for d in root.iterdir()
                  if (d / "minari").is_dir() and not (d / MANIFEST_FILE).is_file())
