"""One tuning budget for every method: a sweep's ``tune:`` section, the selection score, and the picks.

A sweep file with a ``tune:`` section is a tuning sweep (``configs/sweeps/tune_*.yaml``)::

    tune:
      grid:                          # every method of the sweep gets this same grid
        train.lr: [1.0e-4, 3.0e-4, 1.0e-3]
        train.warmup_steps: [200, 2000]
      holdout: 5                     # families whose test tasks are not training tasks: hold out 5 training tasks
      seeds: [100, 101, 102]         # selection evaluation seeds, disjoint from the reported eval.seeds

Each cell of the sweep's ``grid`` is trained once per setting of ``tune.grid`` (its values join the cell's grid
values, so ``sweep.only=train.lr=3e-4`` selects them), and the cell's own evaluation is the **selection score**,
which never touches what a report shows:

- on a family whose test tasks are not training tasks (Point-robot, Cheetah-vel, Ant-dir, Meta-World ML1), the run
  trains without ``holdout`` of its training tasks (``train.holdout``, evenly spaced) and is evaluated on those
  (``eval.tasks=holdout``), at ``seeds``;
- on a family whose test tasks are its training tasks (Cheetah-dir: forward and backward), it trains on them all
  and is evaluated at ``seeds``, which must be disjoint from the reported ``eval.seeds``.

``lpdt tune -c FILE`` runs the cells (as ``lpdt sweep`` would: resumable), then picks, for each method × family
× data (quality, ratio, and any other grid value but the training seed), the setting whose selection score has
the highest mean over training seeds, and writes every cell's score and the picks to ``<runs folder>/tune.json``
(``runs_dir=results`` for the committed copy). A study sweep then names that file::

    tuned: ../../results/tune-cheetah-cpu/tune.json    # beside the sweep file, or from the current folder

and each of its cells runs at its group's pick (the picked values come after the method's overrides and before
the grid's; a cell whose group was not tuned is an error, and so is a tuned key in that sweep's grid). The picked
values are in each run's config, so they are part of its name and the report's cell rows show them.

Why by hand: no tuning library fits a protocol whose unit is a resumable sweep cell on disk and whose score
must come from tasks or seeds kept apart from the reported ones (Ray Tune and Optuna own the trial loop and the
checkpoint layout); what is tuned is a plain grid, so nothing is lost.
"""

from __future__ import annotations

import itertools
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from lpdt.config import Config, parse_yaml, to_dict
from lpdt.envs import family_from_config
from lpdt.errors import ConfigError, DataError
from lpdt.utils import atomic_write_json

TUNE_KEYS = ("grid", "holdout", "seeds", "episodes")
GROUP_KEYS = ("method", "family", "train.quality", "train.ratio")
"""What a pick is made for (with any other grid value but the seed and the tuned keys)."""


@dataclass(frozen=True)
class TuneSpec:
    """A sweep's ``tune:`` section."""

    grid: dict[str, list[Any]]
    """Config key -> the values every method tries (dotted keys, e.g. ``train.lr``)."""
    holdout: int = 5
    """Training tasks held out for the selection score, on families whose test tasks are not training tasks."""
    seeds: tuple[int, ...] = (100, 101, 102)
    """Evaluation seeds of the selection score; disjoint from every cell's reported ``eval.seeds``."""
    episodes: int | None = None
    """Episodes per task of the selection evaluation; None: the cell's ``eval.episodes``."""
    keys: tuple[str, ...] = field(init=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "keys", tuple(self.grid))

    def settings(self) -> list[dict[str, Any]]:
        """Every combination of the grid, in grid order."""
        return [dict(zip(self.keys, combo, strict=True)) for combo in itertools.product(*self.grid.values())]


def parse_tune(raw: Any, where: str) -> TuneSpec:
    """A ``tune:`` mapping checked: a non-empty grid of lists, a whole ``holdout`` >= 1, whole ``seeds`` >= 0."""
    if not isinstance(raw, dict):
        raise ConfigError(f"{where}: 'tune' must be a mapping with a 'grid' (e.g. tune: {{grid: {{train.lr: [1e-4, "
                          "3e-4]}}}}), got {raw!r}")
    bad = sorted(set(raw) - set(TUNE_KEYS))
    if bad:
        raise ConfigError(f"{where}: unknown tune key(s) {bad}; valid: {', '.join(TUNE_KEYS)}")
    grid = raw.get("grid")
    if not isinstance(grid, dict) or not grid:
        raise ConfigError(f"{where}: tune.grid must map config keys to lists of values, e.g. "
                          "{train.lr: [1e-4, 3e-4, 1e-3]}")
    out: dict[str, list[Any]] = {}
    for k, v in grid.items():
        if not isinstance(v, (list, tuple)) or not v:
            raise ConfigError(f"{where}: tune.grid.{k} must be a non-empty list, got {v!r}")
        if k in ("method", "family", "train.seed") or not isinstance(k, str) or "." not in k:
            raise ConfigError(f"{where}: tune.grid.{k}: tune config keys such as train.lr (not method, family or "
                              "the training seed)")
        out[k] = list(v)
    holdout = raw.get("holdout", 5)
    if isinstance(holdout, bool) or not isinstance(holdout, int) or holdout < 1:
        raise ConfigError(f"{where}: tune.holdout={holdout!r} must be a whole number >= 1")
    seeds = raw.get("seeds", [100, 101, 102])
    if (not isinstance(seeds, (list, tuple)) or not seeds
            or any(isinstance(s, bool) or not isinstance(s, int) or s < 0 for s in seeds)):
        raise ConfigError(f"{where}: tune.seeds={seeds!r} must be a non-empty list of whole numbers >= 0")
    episodes = raw.get("episodes")
    if episodes is not None and (isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 1):
        raise ConfigError(f"{where}: tune.episodes={episodes!r} must be a whole number >= 1 (or absent)")
    return TuneSpec(out, holdout, tuple(seeds), episodes)


def uses_holdout(cfg: Config) -> bool:
    """Whether a cell's family scores on held-out training tasks (its test tasks are not training tasks)."""
    fam = family_from_config(cfg)
    return not set(fam.test_tasks) & set(fam.train_tasks)


def selection_overrides(spec: TuneSpec, cfg: Config) -> list[str]:
    """The overrides that make a cell's own evaluation its selection score (see the module docstring).

    ConfigError where the selection seeds meet the cell's reported ``eval.seeds``, or where the family cannot
    spare ``spec.holdout`` training tasks.
    """
    shared = sorted(set(spec.seeds) & set(cfg.eval.seeds))
    if shared:
        raise ConfigError(f"tune.seeds {list(spec.seeds)} share {shared} with the reported eval.seeds "
                          f"{list(cfg.eval.seeds)}: the selection score must not see the reported evaluation; pick "
                          "other tune.seeds")
    out = [f"eval.seeds=[{', '.join(str(s) for s in spec.seeds)}]"]
    if spec.episodes is not None:
        out.append(f"eval.episodes={spec.episodes}")
    if uses_holdout(cfg):
        family_from_config(cfg).holdout_tasks(spec.holdout)  # can the family spare them? (a clear error if not)
        out += [f"train.holdout={spec.holdout}", "eval.tasks=holdout"]
    return out


def setting_overrides(setting: dict[str, Any]) -> list[str]:
    """``{"train.lr": 0.001}`` -> ``["train.lr=0.001"]``."""
    return [f"{k}={json.dumps(v) if isinstance(v, (list, dict)) else v}" for k, v in setting.items()]


def _text(v: Any) -> str:
    return json.dumps(v, sort_keys=True, default=str)


def group_of(cell: Any, spec_keys: tuple[str, ...], value_of: Any) -> dict[str, Any]:
    """The group a cell's pick is made for: :data:`GROUP_KEYS` and its other grid values (not the training seed,
    not the tuned keys). ``value_of(cell, key)`` reads a cell's value (:func:`lpdt.sweep.cell_value`)."""
    keys = list(GROUP_KEYS) + sorted(k for k in cell.values if k not in GROUP_KEYS and k != "train.seed"
                                     and k not in spec_keys)
    return {k: value_of(cell, k) for k in keys}


def eval_score(run_dir: Path, checkpoint: str = "last") -> float:
    """A done cell's selection score: the mean over evaluation seeds in its ``eval/<checkpoint>.json``."""
    path = Path(run_dir) / "eval" / f"{checkpoint}.json"
    try:
        return float(json.loads(path.read_text())["mean"])
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise DataError(f"{path}: no selection score ({e}); re-run `lpdt tune` to evaluate the cell again") from None


def pick(rows: list[dict[str, Any]], spec: TuneSpec) -> list[dict[str, Any]]:
    """Per group, every setting's scores over training seeds and the pick.

    ``rows``: one per cell, ``{"group": {...}, "setting": {...}, "seed": int, "score": float | None}`` (None: not
    done). A group is picked only when every setting has every seed the group has (else ``pick`` is None and
    ``missing`` counts the cells left); the pick is the highest mean, the earlier setting in grid order on a tie.
    """
    groups: dict[str, dict[str, Any]] = {}
    for r in rows:
        g = groups.setdefault(_text(r["group"]), {"group": r["group"], "settings": {}})
        s = g["settings"].setdefault(_text(r["setting"]), {"setting": r["setting"], "scores": {}})
        s["scores"][str(r["seed"])] = r["score"]
    order = [_text(s) for s in spec.settings()]
    out = []
    for g in groups.values():
        seeds = sorted({k for s in g["settings"].values() for k in s["scores"]}, key=int)
        settings = sorted(g["settings"].values(), key=lambda s: order.index(_text(s["setting"]))
                          if _text(s["setting"]) in order else len(order))
        missing = sum(1 for s in settings for k in seeds if s["scores"].get(k) is None)
        missing += (len(order) - len(settings)) * len(seeds)
        table = []
        for s in settings:
            vals = [s["scores"][k] for k in seeds if s["scores"].get(k) is not None]
            mean = sum(vals) / len(vals) if vals else None
            std = math.sqrt(sum((v - mean) ** 2 for v in vals) / len(vals)) if vals else None
            table.append({"setting": s["setting"], "scores": s["scores"], "mean": mean, "std": std, "n": len(vals)})
        best = None
        if not missing:
            best = max(range(len(table)), key=lambda i: (table[i]["mean"], -i))
        out.append({"group": g["group"], "seeds": [int(k) for k in seeds], "settings": table,
                    "pick": None if best is None else table[best]["setting"], "missing": missing})
    return out


def write_picks(path: Path, sweep_name: str, sweep_file: str, spec: TuneSpec, groups: list[dict[str, Any]]) -> None:
    """``tune.json`` (atomic): the protocol, every group's scores and its pick."""
    atomic_write_json(path, {
        "sweep": sweep_name, "sweep_file": sweep_file, "grid": spec.grid, "holdout": spec.holdout,
        "seeds": list(spec.seeds), "episodes": spec.episodes,
        "score": "mean return over the selection seeds on the held-out training tasks (families whose test tasks "
                 "are not training tasks) or on the training tasks at the selection seeds (the others); picked by "
                 "the mean over training seeds",
        "groups": groups,
    })


def picks_table(groups: list[dict[str, Any]], spec: TuneSpec) -> str:
    """A markdown table: one row per group and setting, the pick marked."""
    lines = ["| " + " | ".join([*GROUP_KEYS, *spec.keys, "selection score", "seeds", ""]) + " |",
             "|" + "---|" * (len(GROUP_KEYS) + len(spec.keys) + 3)]
    for g in groups:
        for s in g["settings"]:
            mark = "**pick**" if g["pick"] == s["setting"] else ""
            score = "—" if s["mean"] is None else f"{s['mean']:.1f} ± {s['std']:.1f}"
            lines.append("| " + " | ".join([*(str(g["group"].get(k)) for k in GROUP_KEYS),
                                             *(str(s["setting"].get(k)) for k in spec.keys),
                                             score, f"{s['n']}/{len(g['seeds'])}", mark]) + " |")
        if g["pick"] is None:
            lines.append(f"| {' | '.join(str(g['group'].get(k)) for k in GROUP_KEYS)} | "
                         f"{' | '.join('' for _ in spec.keys)} | not picked: {g['missing']} cell(s) not done | | |")
    return "\n".join(lines)


def read_picks(path: Path) -> dict[str, Any]:
    """A ``tune.json`` (see :func:`write_picks`), checked enough to apply."""
    try:
        d = json.loads(Path(path).read_text())
    except (OSError, ValueError) as e:
        raise ConfigError(f"tuned: {path} cannot be read ({type(e).__name__}: {e}); run `lpdt tune` again") from None
    groups = d.get("groups") if isinstance(d, dict) else None
    if not isinstance(groups, list) or not all(isinstance(g, dict) and "group" in g and "pick" in g for g in groups):
        raise ConfigError(f"tuned: {path} is not a tune.json written by `lpdt tune` (no list of groups with picks); "
                          "run `lpdt tune -c TUNING_SWEEP --pick` to write it again")
    return d


def picked_overrides(picks: dict[str, Any], path: Path, method: str, values: dict[str, Any], cfg: Config,
                     grid_keys: list[str]) -> list[str]:
    """The tuned values of the cell with ``method``, grid ``values`` and config ``cfg`` (its group's pick).

    ConfigError where a tuned key is one of this sweep's grid keys, or no group of the file matches the cell, or
    its group was not picked (cells left).
    """
    tuned = sorted(set(picks.get("grid") or {}) & set(grid_keys))
    if tuned:
        raise ConfigError(f"tuned: {path} picks {tuned}, which this sweep's grid also varies; take them out of the "
                          "grid (the picks set them)")
    own = {"method": method, "family": cfg.family, "train.quality": cfg.train.quality, "train.ratio": cfg.train.ratio}
    for g in picks["groups"]:
        grp = g["group"]
        if all(_same_value(own.get(k, values.get(k, _config_value(cfg, k))), v) for k, v in grp.items()):
            if g["pick"] is None:
                raise ConfigError(f"tuned: {path} has not picked a setting for {grp} yet ({g.get('missing')} tuning "
                                  f"cell(s) not done): finish `lpdt tune -c {picks.get('sweep_file')}` first")
            return setting_overrides(g["pick"])
    raise ConfigError(f"tuned: {path} has no pick for {own} (tuned: "
                      f"{'; '.join(str(g['group']) for g in picks['groups'][:4])}); tune it, or leave it out of this "
                      "sweep")


def _config_value(cfg: Config, key: str) -> Any:
    node: Any = to_dict(cfg)
    for part in key.split("."):
        node = node.get(part) if isinstance(node, dict) else None
    return node


def _same_value(a: Any, b: Any) -> bool:
    if a == b:
        return True
    try:
        return parse_yaml(str(a)) == parse_yaml(str(b))
    except Exception:  # noqa: BLE001 - values that do not parse compare as text
        return str(a) == str(b)
