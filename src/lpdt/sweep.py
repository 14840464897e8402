"""``lpdt sweep``: a grid of runs (methods × families × ratios × qualities × seeds), resumable.

A sweep file (YAML, ``configs/sweeps/``)::

    name: table1-cpu                 # runs go to <runs_dir>/<name>/<cell>
    base: configs/cpu/point_robot.yaml   # preset every cell starts from (path: cwd, then the file's folder)
    overrides: [train.steps=2000]    # applied to every cell
    methods:                         # optional: extra or replaced methods (name -> overrides)
      lpdt-classifier: [model.backbone.kind=pretrained, model.backbone.lm=smollm2-135m, ...]
      corro:                         # or a method with its own preset per family, in place of ``base``
        preset: ../paper/{family}_corro.yaml   # (a known method keeps its overrides; these come after them)
        overrides: [train.eval_every=5000]
    grid:                            # every combination is one cell
      method: [prompt-dt, lpdt-classifier]   # names from lpdt.methods or from ``methods:``
      family: [point_robot]
      train.ratio: [1.0, 0.1]
      train.quality: [expert]
      train.seed: [0, 1, 2]
    family_overrides:                # optional: per family (e.g. its eval target or data budget)
      cheetah_dir: [eval.target=700]
    collect: true                    # collect each family's data first (skips what exists)
    sweep: {executor: process, workers: 2, ray_address: null}

A sweep of sweeps (a table spanning studies, e.g. ``configs/sweeps/table1_cpu.yaml``)::

    name: table1-cpu
    include:                         # sweep files beside this one, whole or in part (``only``)
      - point_robot_cpu_table1.yaml
      - {sweep: cheetah_cpu_r2.yaml, only: "train.ratio=1.0"}
    sweep: {executor: process, workers: 2}

its cells are the included sweeps' cells, each with the name and runs folder its own sweep gives it (see
:func:`_union_sweep`); ``lpdt report --sweep FILE`` reports exactly those cells.

A cell's config is: defaults ← ``base`` (or its method's ``preset``) ← ``overrides`` ←
``family_overrides`` ← the method's overrides ← the grid values ← the command line's ``KEY=VALUE``
(``sweep.*`` keys set the sweep itself). A method's ``preset`` (``{family}`` in it is the cell's family)
is for methods whose reference settings differ per family and live in presets (Meta-DT's learning rates,
CORRO's and CSRO's stage sizes), so a table at the paper's scale runs each at its own preset. Each cell
trains and then evaluates (``eval.*``). Re-running a sweep skips finished cells (their eval file exists),
resumes stopped ones from their last checkpoint, and refuses a cell whose
saved config differs from the one the sweep now asks for (naming the keys), since mixing them
would report one config's results under another's name. Where data and runs live (:data:`PATH_KEYS`) is
not part of that comparison, and a command line's ``data_dir=``/``runs_dir=`` renames no cell (a cell's
name hashes the sweep file's own settings, so moving a data or runs folder keeps every finished cell).
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import os
import time
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import Any

from lpdt import registry
from lpdt.config import Config, config_from_dict, load_yaml, make_config, parse_yaml, saved_run_config, to_dict
from lpdt.errors import ConfigError, DataError
from lpdt.executors import EXECUTORS, run_jobs
from lpdt.methods import METHODS
from lpdt.runs import (
    config_hash,
    evaluated_short_of_budget,
    read_metrics,
    read_run_config,
    read_saved_config,
    resume_may_change,
    stage_seconds,
)
from lpdt.tune import TuneSpec, parse_tune, picked_overrides, read_picks, selection_overrides, setting_overrides

_SPEC_KEYS = ("name", "base", "extends", "overrides", "methods", "grid", "family_overrides", "collect", "sweep",
              "description", "include", "tune", "tuned")
_CELL_KEYS = ("base", "overrides", "methods", "grid", "family_overrides", "tune", "tuned")
"""What makes cells; a sweep of other sweeps (``include``) takes none of them (``collect: false`` it may take:
then none of its cells collects)."""
_SWEEP_KEYS = ("executor", "workers", "threads", "ray_address", "only")
PATH_KEYS = ("data_dir", "runs_dir")
"""Where a cell's data and run live: not part of what the cell is (its saved config may differ in them)."""


@dataclass(frozen=True)
class SweepOptions:
    """How the cells run."""

    executor: str = "process"
    """``process`` (a local pool of ``workers`` processes), ``serial`` (this process) or ``ray``."""
    workers: int = 1
    """Cells run at once (process pool size; Ray runs as many as the cluster's CPUs allow)."""
    threads: int = 0
    """Torch threads per cell. 0: ``executor=ray``, 1 (one CPU a task); else ``OMP_NUM_THREADS`` when it is set,
    else the machine's cores shared among the cells that run at once (``serial``: torch's default). Set it (or
    ``OMP_NUM_THREADS``) when other jobs share the machine: a pool whose last cell runs alone would otherwise
    take every core."""
    ray_address: str | None = None
    """``executor=ray``: the cluster to join (``auto``, ``ray://host:10001``); None starts a local one."""
    only: str | None = None
    """Run only the cells whose grid values match, e.g. ``family=cheetah_dir,train.seed=0`` (keys of
    ``grid``, ``method`` included; several values of one key with ``|``: ``method=prompt-dt|lpdt``).
    The other cells are left as they are (listed as not selected)."""


@dataclass(frozen=True)
class Cell:
    """One run of a sweep."""

    method: str
    values: dict[str, Any]
    """Grid values of this cell (dotted keys, ``method`` excluded)."""
    config: Config
    collect: bool = False
    """Whether its sweep collects the family's data (its collect settings) before training it."""

    @property
    def run_dir(self) -> Path:
        return Path(self.config.runs_dir) / self.config.name


@dataclass(frozen=True)
class Sweep:
    """A loaded sweep file: its cells and how to run them."""

    name: str
    path: Path
    cells: list[Cell]
    options: SweepOptions
    collect: bool = False
    families: list[str] = field(default_factory=list)
    tune: TuneSpec | None = None
    """A tuning sweep's ``tune:`` section (:mod:`lpdt.tune`); None for a study sweep."""


def _as_list(x: Any, where: str) -> list:
    if isinstance(x, (list, tuple)):
        return list(x)
    raise ConfigError(f"{where} must be a list, got {x!r}")


def _split_overrides(overrides: list[str]) -> tuple[dict[str, Any], list[str]]:
    """``sweep.*`` overrides (for the sweep itself) apart from the cells' config overrides."""
    sweep, rest = {}, []
    for o in overrides:
        key, _, raw = o.partition("=")
        if key.startswith("sweep."):
            k = key.split(".", 1)[1]
            if k not in _SWEEP_KEYS:
                valid = ", ".join("sweep." + s for s in _SWEEP_KEYS)
                raise ConfigError(f"unknown sweep key 'sweep.{k}'; valid: {valid}")
            sweep[k] = parse_yaml(raw) if raw else None
        else:
            rest.append(o)
    return sweep, rest


def _options(d: dict[str, Any]) -> SweepOptions:
    bad = sorted(set(d) - set(_SWEEP_KEYS))
    if bad:
        raise ConfigError(f"unknown sweep key(s) {bad}; valid: {', '.join(_SWEEP_KEYS)}")
    opts = SweepOptions(**d)
    if opts.executor not in EXECUTORS:
        raise ConfigError(f"sweep.executor={opts.executor!r} is not one of {', '.join(EXECUTORS)}")
    if not isinstance(opts.workers, int) or opts.workers < 1:
        raise ConfigError(f"sweep.workers={opts.workers!r} must be an integer >= 1")
    if not isinstance(opts.threads, int) or isinstance(opts.threads, bool) or opts.threads < 0:
        raise ConfigError(f"sweep.threads={opts.threads!r} must be an integer >= 0 (0: OMP_NUM_THREADS, else the "
                          "cores shared among the cells that run at once)")
    if opts.only is not None:
        _parse_only(opts.only)
    return opts


def _parse_only(only: str) -> dict[str, set[str]]:
    """``"family=cheetah_dir,method=a|b"`` -> ``{"family": {"cheetah_dir"}, "method": {"a", "b"}}``."""
    out: dict[str, set[str]] = {}
    for part in str(only).split(","):
        key, eq, vals = part.strip().partition("=")
        if not eq or not key or not vals:
            raise ConfigError(f"sweep.only={only!r}: write KEY=VALUE[|VALUE...] pairs separated by commas, "
                              "e.g. sweep.only=family=cheetah_dir,train.seed=0")
        out.setdefault(key, set()).update(v.strip() for v in vals.split("|"))
    return out


_ABSENT = object()


def cell_value(cell: Cell, key: str) -> Any:
    """A cell's value of a grid key; where its grid lacks the key (a cell of a sweep of sweeps, or a key that no
    grid varies), its config's value (``train.ratio`` of a cell whose sweep has one ratio); ``_ABSENT`` for a key
    the config does not have either."""
    if key == "method":
        return cell.method
    if key in cell.values:
        return cell.values[key]
    node: Any = to_dict(cell.config)
    for part in key.split("."):
        node = node.get(part, _ABSENT) if isinstance(node, dict) else _ABSENT
    return node


def _same(value: Any, text: str) -> bool:
    """Whether a cell's value is the one ``sweep.only`` wrote: as text, or as the value the text parses to
    (``700`` matches a config's ``700.0``, ``true`` a ``True``)."""
    if str(value) == text:
        return True
    try:
        return parse_yaml(text) == value
    except Exception:  # noqa: BLE001 - text that does not parse is compared as text only
        return False


def select_cells(sweep: Sweep) -> list[Cell]:
    """The cells ``sweep.options.only`` selects (all without it); a key not in the grid is an error."""
    if sweep.options.only is None:
        return list(sweep.cells)
    want = _parse_only(sweep.options.only)
    keys = {"method", *(k for c in sweep.cells for k in c.values)}
    bad = sorted(k for k in set(want) - keys if not sweep.cells or cell_value(sweep.cells[0], k) is _ABSENT)
    if bad:
        raise ConfigError(f"sweep.only: {bad} not among the grid keys {sorted(keys)} (nor config keys)")
    have = {k: list(dict.fromkeys(str(cell_value(c, k)) for c in sweep.cells)) for k in want}
    for k, vals in want.items():
        missing = sorted(v for v in vals if not any(_same(cell_value(c, k), v) for c in sweep.cells))
        if missing:
            raise ConfigError(f"sweep.only={sweep.options.only}: {k}={'|'.join(missing)} matches no cell; "
                              f"the grid's values of {k}: {'|'.join(have[k])}")
    chosen = [c for c in sweep.cells
              if all(any(_same(cell_value(c, k), v) for v in vals) for k, vals in want.items())]
    if not chosen:
        grid = "; ".join(f"{k}: {'|'.join(v)}" for k, v in have.items())
        raise ConfigError(f"sweep.only={sweep.options.only}: no cell has all of these values together ({grid})")
    return chosen


def _resolve_base(base: str | None, sweep_file: Path) -> str | None:
    if not base:
        return None
    for cand in (Path(base), sweep_file.parent / base):
        if cand.is_file():
            return str(cand)
    raise ConfigError(f"sweep {sweep_file}: base preset {base!r} not found (looked in the current folder and "
                      "beside the sweep file)")


def _resolve_file(name: str, sweep_file: Path, key: str) -> Path:
    """A file a sweep names (``tuned:``): from the current folder, else beside the sweep file."""
    for cand in (Path(name), sweep_file.parent / name):
        if cand.is_file():
            return cand
    how = " (a tuning sweep's picks: `lpdt tune -c TUNING_SWEEP` writes them, `--pick runs_dir=results` from the " \
          "committed cells)" if key == "tuned" else ""
    raise ConfigError(f"sweep {sweep_file}: {key} file {name!r} not found (looked in the current folder and beside "
                      f"the sweep file){how}")


def _method_entry(name: str, v: Any, where: str) -> tuple[list[str], str | None]:
    """A ``methods:`` entry: a list of overrides (replacing a known method's), or ``{preset: FILE,
    overrides: [...]}``: the method's own preset in place of the sweep's ``base`` (``{family}`` in FILE is
    the cell's family), with a known method's overrides (:data:`lpdt.methods.METHODS`) kept and the
    entry's own after them, so ``meta-dt: {preset: ../paper/{family}_metadt.yaml}`` is Meta-DT there."""
    if isinstance(v, dict):
        bad = sorted(set(v) - {"preset", "overrides"})
        if bad or not isinstance(v.get("preset"), str) or not v["preset"]:
            raise ConfigError(f"{where} must be a list of overrides or {{preset: FILE, overrides: [...]}} "
                              f"(FILE may name {{family}}), got {v!r}")
        own = [str(o) for o in _as_list(v.get("overrides") or [], f"{where}.overrides")]
        return list(METHODS.get(name, [])) + own, v["preset"]
    return [str(o) for o in _as_list(v, where)], None


def _fmt(v: Any) -> str:
    return str(v).replace("/", "-")


def _read_spec(path: Path, seen: tuple[Path, ...] = ()) -> dict[str, Any]:
    """A sweep file's keys; with ``extends: OTHER.yaml`` (beside it), OTHER's keys under them.

    The file's own keys replace OTHER's, except ``methods`` and ``family_overrides``, which merge entry by
    entry. So an arm of a study (another grid over the same settings) is a few lines, not a copy.
    """
    spec = load_yaml(path)
    unknown = sorted(set(spec) - set(_SPEC_KEYS))
    if unknown:
        raise ConfigError(f"sweep {path}: unknown key(s) {unknown}; valid: {', '.join(_SPEC_KEYS)}")
    parent = spec.pop("extends", None)
    if not parent:
        return spec
    ppath = path.parent / str(parent)
    if not ppath.is_file():
        raise ConfigError(f"sweep {path}: extends {parent!r}, but {ppath} is not a file")
    if ppath.resolve() in seen or ppath.resolve() == path.resolve():
        raise ConfigError(f"sweep {path}: extends {parent!r} in a cycle")
    out = _read_spec(ppath, (*seen, path.resolve()))
    for k in ("methods", "family_overrides"):
        if k in spec:
            spec[k] = {**(out.get(k) or {}), **(spec[k] or {})}
    return {**out, **spec}


def load_sweep(path: str | Path, overrides: list[str] | None = None, _including: tuple[Path, ...] = ()) -> Sweep:
    """Read a sweep file and build every cell's config (validated: a bad cell fails before any runs)."""
    path = Path(path)
    if not path.is_file():
        here = Path("configs") / "sweeps"
        known = sorted(p.name for p in here.glob("*.yaml")) if here.is_dir() else []
        raise ConfigError(f"sweep file {str(path)!r} not found; sweep files live in configs/sweeps/"
                          + (f" ({', '.join(known[:8])}{', ...' if len(known) > 8 else ''})" if known else ""))
    spec = _read_spec(path)
    name = str(spec.get("name") or path.stem)
    sweep_over, cell_over = _split_overrides(list(overrides or []))
    if spec.get("include") is not None:
        return _union_sweep(path, spec, name, sweep_over, cell_over, (*_including, path.resolve()))
    # where data and runs live is not what a cell is: a command line's data_dir=/runs_dir= moves them without
    # renaming a cell (its name hashes the sweep file's own settings)
    cell_over_id = [o for o in cell_over if o.partition("=")[0].strip() not in PATH_KEYS]
    options = _options({**(spec.get("sweep") or {}), **sweep_over})
    base = _resolve_base(spec.get("base"), path)
    common = [str(o) for o in _as_list(spec.get("overrides") or [], "overrides")]
    methods: dict[str, list[str]] = dict(METHODS)
    method_preset: dict[str, str] = {}
    for k, v in (spec.get("methods") or {}).items():
        methods[k], preset = _method_entry(k, v, f"sweep {path}: methods.{k}")
        if preset is not None:
            method_preset[k] = preset
    fam_over = {k: [str(o) for o in _as_list(v, f"family_overrides.{k}")]
                for k, v in (spec.get("family_overrides") or {}).items()}
    grid = spec.get("grid") or {}
    if not isinstance(grid, dict) or "method" not in grid:
        raise ConfigError(f"sweep {path}: 'grid' must be a mapping with at least a 'method' list")
    keys = list(grid)
    values = [_as_list(grid[k], f"grid.{k}") for k in keys]
    for m in grid["method"]:
        if m not in methods:
            raise ConfigError(f"sweep {path}: unknown method {m!r}; known: {', '.join(methods)}")
    tune = parse_tune(spec["tune"], f"sweep {path}") if spec.get("tune") is not None else None
    if tune is not None and set(tune.keys) & set(keys):
        raise ConfigError(f"sweep {path}: {sorted(set(tune.keys) & set(keys))} are in both grid and tune.grid; "
                          "keep each in one")
    tuned = tuned_path = None
    if spec.get("tuned"):
        tuned_path = _resolve_file(str(spec["tuned"]), path, "tuned")
        tuned = read_picks(tuned_path)
    cells = []
    for combo, setting in itertools.product(itertools.product(*values), tune.settings() if tune else [{}]):
        v = dict(zip(keys, combo, strict=True))
        method = v.pop("method")
        grid_over = [f"{k}={val}" for k, val in v.items()]
        fam = v.get("family") or (load_yaml(base).get("family") if base else None) or Config().family
        own = common + fam_over.get(str(fam), []) + methods[method]
        try:
            cell_base = (_resolve_base(method_preset[method].replace("{family}", str(fam)), path)
                         if method in method_preset else base)
            if tuned is not None:  # the group's picked setting, after the method's overrides
                pre = make_config(cell_base, own + grid_over + cell_over)
                own = own + picked_overrides(tuned, tuned_path, method, v, pre, keys)
            head = own + grid_over + setting_overrides(setting)
            # a tuning cell's own evaluation is its selection score (lpdt.tune): those overrides come last
            select = selection_overrides(tune, make_config(cell_base, head + cell_over)) if tune is not None else []
            cfg = make_config(cell_base, head + cell_over + select)
            id_cfg = cfg if cell_over_id == cell_over else make_config(cell_base, head + cell_over_id + select)
        except ConfigError as e:
            raise ConfigError(f"sweep {path}, cell {method} {v}{' ' + str(setting) if setting else ''}: {e}") from None
        v.update(setting)
        t = cfg.train
        cell_name = (f"{method}_{_fmt(cfg.family)}_{t.quality}-r{t.ratio}_{config_hash(id_cfg)}_s{t.seed}")
        cfg = config_from_dict({**to_dict(cfg), "name": cell_name, "method": method,
                                "runs_dir": str(Path(cfg.runs_dir) / name)})
        cells.append(Cell(method, v, cfg, bool(spec.get("collect", False))))
    names = [c.config.name for c in cells]
    if len(set(names)) != len(names):
        dup = sorted({n for n in names if names.count(n) > 1})
        raise ConfigError(f"sweep {path}: cells {dup[:3]} have the same config; remove the duplicate grid values")
    families = list(dict.fromkeys(c.config.family for c in cells))
    return Sweep(name, path, cells, options, bool(spec.get("collect", False)), families, tune)


def _union_sweep(path: Path, spec: dict[str, Any], name: str, sweep_over: dict[str, Any],
                 cell_over: list[str], chain: tuple[Path, ...]) -> Sweep:
    """A sweep of other sweeps' cells (``include: [A.yaml, B.yaml]``, beside it): each cell keeps the name,
    config and runs folder its own sweep gives it, so a cell that sweep finished (or that is committed under
    ``results/<its sweep's name>/``) counts as done here too. A cell in two included sweeps is one cell.

    This is how a table spanning studies is one sweep: Table 1 is the union of each family's study, whose
    per-method budgets (CORRO's updates are not a DT's steps) stay where they are set. The command line's
    ``KEY=VALUE`` reach every included cell; the union's own ``sweep:`` options run them.
    """
    own = sorted(k for k in _CELL_KEYS if spec.get(k) not in (None, [], {}))
    if own:
        raise ConfigError(f"sweep {path}: 'include' makes a sweep of other sweeps' cells; it takes no {own} of its "
                          "own (set them in the included sweep files)")
    if spec.get("collect") not in (None, False):
        raise ConfigError(f"sweep {path}: a sweep of sweeps collects as its included sweeps say (their own "
                          "'collect'); it takes only 'collect: false' (no cell collects)")
    cells: list[Cell] = []
    seen: set[Path] = set()
    for entry in _as_list(spec["include"], "include"):
        f, only = entry, None
        if isinstance(entry, dict):  # {sweep: FILE, only: "train.ratio=1.0"}: part of that sweep
            bad = sorted(set(entry) - {"sweep", "only"})
            if bad or "sweep" not in entry:
                raise ConfigError(f"sweep {path}: an include entry is FILE or {{sweep: FILE, only: KEY=VALUE,...}}, "
                                  f"got {entry!r}")
            f, only = entry["sweep"], entry.get("only")
        sub_path = path.parent / str(f)
        if sub_path.resolve() in chain:
            raise ConfigError(f"sweep {path}: includes {f!r}, which includes it back (a cycle)"
                              if sub_path.resolve() != path.resolve() else f"sweep {path}: includes itself")
        if not sub_path.is_file():
            raise ConfigError(f"sweep {path}: includes {f!r}, but {sub_path} is not a file")
        sub = load_sweep(sub_path, cell_over + ([f"sweep.only={only}"] if only else []), chain)
        for c in select_cells(sub):
            if c.run_dir not in seen:
                seen.add(c.run_dir)
                cells.append(c if spec.get("collect") is None else dataclasses.replace(c, collect=False))
    if not cells:
        raise ConfigError(f"sweep {path}: 'include' lists no sweep with cells")
    options = _options({**(spec.get("sweep") or {}), **sweep_over})
    families = list(dict.fromkeys(c.config.family for c in cells))
    return Sweep(name, path, cells, options, any(c.collect for c in cells), families)


def _differences(a: dict[str, Any], b: dict[str, Any], prefix: str = "") -> list[str]:
    out = []
    for k in sorted(set(a) | set(b)):
        x, y = a.get(k), b.get(k)
        if isinstance(x, dict) and isinstance(y, dict):
            out += _differences(x, y, f"{prefix}{k}.")
        elif x != y:
            out.append(f"{prefix}{k}: {x!r} -> {y!r}")
    return out


def _with_defaults(saved: dict[str, Any], defaults: dict[str, Any]) -> dict[str, Any]:
    """``saved`` with every key it lacks taken from ``defaults`` (nested sections too).

    A key missing from a saved run config is an option added after the run was made. Most options are
    added with a default that keeps the earlier behaviour (``collect.rollout_noise=1.0``, the
    policy's full noise, as before), so the run had that default; those whose default changed the
    behaviour are in :func:`lpdt.config.legacy_values`, filled in first (:func:`saved_run_config`).
    Comparing without them would refuse every run older than the option.
    """
    out = dict(saved)
    for k, v in defaults.items():
        if k not in out:
            out[k] = v
        elif isinstance(v, dict) and isinstance(out[k], dict):
            out[k] = _with_defaults(out[k], v)
    return out


def cell_state(cell: Cell) -> str:
    """``done`` (evaluated), ``stopped`` (trained partly or fully, not evaluated) or ``new``.

    A saved config that differs from the cell's is a ConfigError naming the differences; keys the
    saved config lacks (options newer than the run) count as their defaults (:func:`_with_defaults`). Keys a
    resume may change (:func:`lpdt.runs.resume_may_change`, less ``collect.*``) are no mismatch: a run
    saved with a shorter ``train.steps`` (not in a run's name) is ``stopped``, and :func:`run_cell` trains it on to the
    sweep's budget and evaluates it again; a longer saved budget than the sweep's is a mismatch.
    """
    run = cell.run_dir
    saved_path = run / "config.yaml"
    if not saved_path.is_file():
        return "new"
    saved = read_saved_config(run)
    want = to_dict(registry.get_learner(cell.config).resolve(cell.config))
    have = _with_defaults(saved_run_config(saved), to_dict(Config()))
    for d in (want, have):  # other learners' option groups shape nothing this run does (nor its name)
        for sec in registry.foreign_sections(cell.config.model.variant):
            d["model"].pop(sec, None)
    for section, keys in registry.foreign_eval_keys(cell.config.model.variant).items():
        if section not in (saved.get("model") or {}):  # written before that method existed: its eval options
            for d in (want, have):                      # do not apply (Meta-DT's eval.metadt_*)
                for k in keys:
                    d.get("eval", {}).pop(k, None)
    if "method" not in saved:  # run before runs stored their method name: the label is not a difference
        want.pop("method", None)
        have.pop("method", None)
    for d in (want, have):  # a moved data or runs folder is the same experiment
        for k in PATH_KEYS:
            d.pop(k, None)
    diff = _differences(have, want)
    longer = int(want["train"]["steps"]) > int(have["train"]["steps"])
    # what a resume may change (a longer train.steps, the logging and checkpoint cadence, eval.*) continues the
    # cell under the sweep's config; anything else — a shorter budget, other data (collect.*) — is another experiment
    hard = [d for d in diff if not resume_may_change(d.split(":")[0]) or d.startswith("collect.")
            or (d.startswith("train.steps:") and not longer)]
    if hard:
        raise CellMismatch(
            f"sweep cell {run} was run with another config ({'; '.join(hard[:4])}); to run this config, give the "
            "sweep another name (or move that folder away)"
        )
    if longer:  # trained (and evaluated) for a shorter budget: the sweep trains it on
        return "stopped"
    ev = run / "eval" / f"{cell.config.eval.checkpoint}.json"
    learner = registry.get_learner(cell.config)  # eval.steps: done when each of those checkpoints is evaluated too
    ecfgs = [dataclasses.replace(cell.config.eval, checkpoint=str(s)) for s in cell.config.eval.steps]
    steps = [run / "eval" / f"{learner.result_label(cell.config, e)}.json" for e in ecfgs]
    if ev.is_file() and all(p.is_file() for p in steps):
        try:
            got = json.loads(ev.read_text())
        except (json.JSONDecodeError, UnicodeDecodeError, OSError):
            got = None
        if not isinstance(got, dict):
            raise DataError(f"{ev} is damaged (not a JSON object); delete it and re-run the sweep to evaluate the "
                            "cell again (its training is kept)")
        if evaluated_short_of_budget(got, cell.config.train.steps) is None:
            return "done"  # else: trained on to a longer budget and stopped before its new evaluation
    if (run / "checkpoints" / "last.json").is_file():  # a damaged pointer: said now, not after other cells ran
        from lpdt.runs.checkpoint import checkpoint_step

        checkpoint_step(run)
    return "stopped"


class CellMismatch(ConfigError):
    """A cell's run folder holds a run of another config."""


def cell_status(cell: Cell) -> tuple[str, str]:
    """:func:`cell_state`, or ``("mismatch" | "damaged", why)`` instead of its error (for ``--list``)."""
    try:
        return cell_state(cell), ""
    except CellMismatch as e:
        return "mismatch", str(e)
    except DataError as e:
        return "damaged", str(e)


def _sizes(cfg: Config) -> tuple[int, int]:
    """A cell's samples per training step (its learner's :meth:`~lpdt.learners.base.Learner.step_batch`: DT
    sequences, CORRO's transitions) and env steps of its evaluation (what its cost scales with)."""
    from lpdt.envs import family_from_config
    fam = family_from_config(cfg)
    batch = registry.get_learner(cfg).step_batch(cfg, len(fam.training_tasks(cfg.train.holdout)))
    return batch, len(fam.test_tasks) * cfg.eval.episodes * len(cfg.eval.seeds) * fam.max_episode_steps


def measured_seconds(run: Path) -> tuple[float, float, float, int] | None:
    """What a finished run cost: ``(seconds per main-stage step, seconds of its stages before the main one,
    seconds of its evaluation, steps)`` from its ``metrics.jsonl`` (the loop's ``steps_per_s`` windows,
    Meta-DT's ``wm_train_s``, a learner stage's ``stage_train_s``) and ``eval/last.json``
    (``timing.rollout_s``); None when the log has no throughput records."""
    recs = read_metrics(run / "metrics.jsonl")
    windows = [r for r in recs if isinstance(r.get("steps_per_s"), (int, float)) and r["steps_per_s"] > 0
               and "stage" not in r]
    if not windows:
        return None
    t, prev = 0.0, 0
    for r in windows:
        t += (int(r["step"]) - prev) / float(r["steps_per_s"])
        prev = int(r["step"])
    try:
        ev = float(sum(json.loads((run / "eval" / "last.json").read_text()).get("timing", {}).get("rollout_s", [])))
    except (OSError, ValueError, AttributeError, TypeError):
        ev = 0.0
    return t / max(prev, 1), stage_seconds(recs), ev, prev


def neighbour_runs(cells: list[Cell], siblings: bool = False) -> list[Cell]:
    """Finished runs that are not cells of this sweep but sit in its cells' study folders (another sweep of
    the same name, e.g. the Cheetah-dir CORRO cells beside a Cheetah-vel-only sweep), as cells, so that
    :func:`estimate_costs` can draw on them; ``siblings``: those of the *other* study folders beside them
    instead (``results/cheetah-cpu/`` beside ``results/cheetah-cpu-r2/``). A folder whose config cannot be
    read is passed over."""
    from lpdt.report.cells import method_label

    mine = {c.run_dir.resolve() for c in cells}
    studies = {c.run_dir.parent for c in cells}
    if siblings:
        studies = {s for p in {s.parent for s in studies} if p.is_dir() for s in p.iterdir()
                   if s.is_dir()} - studies
    out: list[Cell] = []
    for study in sorted(studies):
        if not study.is_dir():
            continue
        for run in sorted(study.iterdir()):
            if run.resolve() in mine or not (run / "eval" / "last.json").is_file():
                continue
            try:
                cfg = read_run_config(run)
            except (ConfigError, DataError, OSError, ValueError, TypeError, KeyError):
                continue
            # found where it is, whatever runs_dir it was trained under; a run made before runs stored their
            # method is named as the report names it
            cfg = dataclasses.replace(cfg, runs_dir=str(study), name=run.name)
            out.append(Cell(method=method_label(cfg), values={}, config=cfg))
    return out


def _per_sample(c: Cell) -> tuple[float, float, float] | None:
    """A finished run's cost as ``(seconds per sample-step, seconds of its stages, seconds per eval env step)``."""
    if (m := measured_seconds(c.run_dir)) is None:
        return None
    batch, env_steps = _sizes(c.config)
    return m[0] / batch, m[1], m[2] / max(env_steps, 1)


def estimate_costs(cells: list[Cell], states: dict[Path, str], neighbours: list[Cell] = (),
                   siblings: list[Cell] = ()) -> dict[Path, tuple[float, str] | None]:
    """Seconds each not-done cell should take (training + evaluation), from the sweep's finished cells
    and any finished ``neighbours`` (:func:`neighbour_runs`).

    A cell is estimated from the finished cells of its method and family, else from the finished runs of
    other studies (``siblings``, :func:`neighbour_runs` with ``siblings=True``) of its method, family and
    :meth:`~lpdt.learners.base.Learner.cost_key` — a learner without one takes none from there, since
    another study may have run it at another size — (a step's cost need not grow in proportion to its batch
    across families: in round one an LPDT step took 1.3-1.5 s with Cheetah-vel's 45 sequences and 0.4-1.2 s
    with Cheetah-dir's 16), else from its method's cells on
    other families, else (a DT-family method with none finished, e.g. Prompt-Rein beside Prompt-DT) from the
    finished cells of other methods with the same :meth:`~lpdt.learners.base.Learner.cost_key` (the backbone),
    on its family first; each fallback is said. Their seconds per training sample
    (:meth:`~lpdt.learners.base.Learner.step_batch`) are scaled by the cell's batch and its ``train.steps``,
    their evaluation's seconds by its evaluation's env steps, and their stages' seconds added as they were.
    A stopped cell counts only its main-stage steps left. It is the cost on the machine that ran those cells,
    under the load it had.
    """
    done: dict[tuple[str, str], list[tuple[float, float, float]]] = {}
    by_backbone: dict[tuple[str, str], list[tuple[str, tuple[float, float, float]]]] = {}
    for c in [*cells, *neighbours]:
        if states.get(c.run_dir, "done") == "done" and (x := _per_sample(c)) is not None:
            done.setdefault((c.method, c.config.family), []).append(x)
            if (bk := registry.get_learner(c.config).cost_key(c.config)) is not None:
                by_backbone.setdefault((bk, c.config.family), []).append((c.method, x))
    sib_x: dict[Path, tuple[str, tuple[float, float, float]]] | None = None  # read on first need
    out: dict[Path, tuple[float, str] | None] = {}
    for c in cells:
        if states.get(c.run_dir) == "done":
            continue
        basis = done.get((c.method, c.config.family))
        where = f"{len(basis)} finished {c.method} cell(s) on {c.config.family}" if basis else ""
        bk = registry.get_learner(c.config).cost_key(c.config)
        if not basis and bk is not None and siblings:
            if sib_x is None:
                sib_x = {s.run_dir: (k, x) for s in siblings if (k := registry.get_learner(s.config).cost_key(s.config))
                         is not None and (x := _per_sample(s)) is not None}
            sib = [s for s in siblings if s.method == c.method and s.config.family == c.config.family
                   and s.run_dir in sib_x and sib_x[s.run_dir][0] == bk]
            basis = [sib_x[s.run_dir][1] for s in sib]
            where = (f"{len(basis)} finished {c.method} run(s) on {c.config.family} in "
                     f"{', '.join(sorted({s.run_dir.parent.name for s in sib}))}" if basis else "")
        if not basis:
            other = {f: v for (m, f), v in done.items() if m == c.method}
            basis = [x for v in other.values() for x in v]
            where = f"{len(basis)} finished {c.method} cell(s) on {', '.join(sorted(other))}, scaled" if basis else ""
        if not basis and bk is not None:
            fams = [c.config.family] if (bk, c.config.family) in by_backbone else \
                sorted(f for (k, f) in by_backbone if k == bk)
            same = [x for f in fams for x in by_backbone[(bk, f)]]
            basis = [x for _, x in same]
            names = sorted({m for m, _ in same})
            where = (f"{len(basis)} finished cell(s) of the same backbone ({', '.join(names)} on "
                     f"{', '.join(fams)}), scaled" if basis else "")
        if not basis:
            out[c.run_dir] = None
            continue
        left = c.config.train.steps
        if states.get(c.run_dir) == "stopped":
            from lpdt.runs.checkpoint import checkpoint_step

            try:
                left = max(0, left - checkpoint_step(c.run_dir))
            except (DataError, OSError, ValueError):
                pass
        batch, env_steps = _sizes(c.config)
        per_seq, stages, per_env = (sum(b[i] for b in basis) / len(basis) for i in range(3))
        out[c.run_dir] = (per_seq * batch * left + stages + per_env * env_steps, where)
    return out


def run_cell(config: dict[str, Any], progress: Any = None) -> dict[str, Any]:
    """Train (or resume) and evaluate one cell; a picklable job for every executor. A cell whose run folder
    another process is training now (:func:`lpdt.train.loop.run_lock`) is skipped: its summary says ``busy``
    and who holds it, and the sweep goes on with the other cells."""
    from lpdt.errors import RunBusy
    from lpdt.train.loop import run_lock

    cfg = config_from_dict(config)
    run = Path(cfg.runs_dir) / cfg.name
    try:
        with run_lock(run):
            return _run_cell(cfg, run)
    except RunBusy as e:
        print(f"{cfg.name}: skipped, {e}", flush=True)
        return {"run": cfg.name, "busy": str(e)}


def _run_cell(cfg: Config, run: Path) -> dict[str, Any]:
    import torch

    from lpdt.eval.evaluate import evaluate_run, evaluate_steps, result_label
    from lpdt.runs.checkpoint import find_checkpoint
    from lpdt.train.loop import train

    tic = time.perf_counter()
    steps_done = 0
    if (run / "checkpoints" / "last.json").is_file():
        steps_done = int(find_checkpoint(run).name.split("_")[-1])
    if steps_done < cfg.train.steps:
        print(f"{cfg.name}: training steps {steps_done + 1:,}-{cfg.train.steps:,}", flush=True)
        train(cfg, resume=(run / "config.yaml").is_file(), progress="lines")
    train_s = time.perf_counter() - tic
    own = run / "eval" / f"{result_label(cfg, cfg.eval)}.json"
    res = json.loads(own.read_text()) if own.is_file() else None
    if res is not None and int(res.get("step", cfg.train.steps)) < cfg.train.steps:  # before a longer budget
        res = None  # (eval.steps keeps the earlier steps' evaluations, from their checkpoints)
    if res is None:
        print(f"{cfg.name}: evaluating ({len(cfg.eval.seeds)} seeds x {cfg.eval.episodes} episodes a task)",
              flush=True)
        res = evaluate_run(run, cfg.eval, device=cfg.device)
    evaluate_steps(run, cfg, device=cfg.device)  # eval.steps: the earlier checkpoints, return against budget
    return {"run": cfg.name, "mean": res["mean"], "std": res["std"], "resumed_from": steps_done,
            "train_s": train_s, "total_s": time.perf_counter() - tic, "threads": torch.get_num_threads()}


def cell_threads(o: SweepOptions, parallel: int) -> int | None:
    """Torch threads for each of ``parallel`` cells run at once: ``sweep.threads``, else ``OMP_NUM_THREADS``
    (what a user who sets it means, though a pool worker's torch would be told otherwise), else the cores shared
    among the cells (Ray: 1, one CPU a task). None: leave torch's default (a serial sweep without either)."""
    if o.threads:
        return o.threads
    if o.executor == "ray":
        return 1
    env = os.environ.get("OMP_NUM_THREADS", "").strip()
    if env.isdigit() and int(env) > 0:
        return int(env)
    return None if o.executor == "serial" else max(1, (os.cpu_count() or 1) // max(1, parallel))


def _worker_setup(threads: int = 1) -> None:
    """Cells in pool/Ray workers: a share of the cores each, so parallel cells do not oversubscribe."""
    import torch

    torch.set_num_threads(max(1, int(threads)))


def run_sweep(sweep: Sweep, progress: bool = True) -> list[dict[str, Any]]:
    """Collect (when asked), then run every cell that is not done; returns one summary per cell.

    Cells are told apart by their run folder (two studies in a sweep of sweeps may give cells of one config,
    hence one name, each in its own folder). Each distinct dataset the cells left need (family, data folder,
    collect settings) is collected once, by the cells whose sweep says ``collect: true``.
    """
    chosen = select_cells(sweep)
    states = {c.run_dir: cell_state(c) for c in chosen}  # refuses mismatched cells before any work
    todo = [c for c in chosen if states[c.run_dir] != "done"]
    n_done = len(chosen) - len(todo)
    picked = f" ({len(chosen)} selected by sweep.only={sweep.options.only})" if sweep.options.only else ""
    print(f"sweep {sweep.name}: {len(sweep.cells)} cells{picked} ({n_done} done, "
          f"{sum(s == 'stopped' for s in states.values())} to resume, {sum(s == 'new' for s in states.values())} new); "
          f"executor {sweep.options.executor}, workers {sweep.options.workers}", flush=True)
    datasets: dict[str, Cell] = {}
    for c in todo:
        if c.collect:  # the first such cell's collect settings (base preset + overrides) per dataset
            key = json.dumps([c.config.family, str(c.config.data_dir), to_dict(c.config)["collect"]],
                             sort_keys=True, default=str)
            datasets.setdefault(key, c)
    if datasets:
        from lpdt.collect.pipeline import collect

        for c in datasets.values():
            collect(c.config, progress=progress)
    summaries: dict[Path, dict[str, Any]] = {}

    def on_result(i: int, res: dict[str, Any]) -> None:
        summaries[todo[i].run_dir] = res
        if "busy" in res:
            print(f"  [{len(summaries)}/{len(todo)}] {res['run']}: skipped (another process is training it)",
                  flush=True)
            return
        resumed = f", resumed at step {res['resumed_from']}" if res["resumed_from"] else ""
        print(f"  [{len(summaries)}/{len(todo)}] {res['run']}: return {res['mean']:.2f} ± {res['std']:.2f} "
              f"(train {res['train_s']:.0f} s{resumed})", flush=True)

    o = sweep.options
    threads = cell_threads(o, min(o.workers, len(todo) or 1))
    if o.executor == "serial" and threads is not None:
        _worker_setup(threads)  # the cells run in this process
    run_jobs(run_cell, [(to_dict(c.config),) for c in todo], o.executor, o.workers, on_result=on_result,
             initializer=None if o.executor == "serial" else partial(_worker_setup, threads),
             ray_address=o.ray_address)
    out = []
    for c in sweep.cells:
        if c.run_dir in summaries:
            state = "skipped (busy)" if "busy" in summaries[c.run_dir] else "ran"
            out.append({"method": c.method, **c.values, **summaries[c.run_dir], "state": state})
        elif c.run_dir not in states:
            out.append({"method": c.method, **c.values, "run": c.config.name, "state": "not selected"})
        else:
            out.append({"method": c.method, **c.values, "run": c.config.name, "state": "skipped (done)"})
    folders = sorted({str(c.run_dir.parent) for c in sweep.cells})
    where = folders[0] if len(folders) == 1 else f"{len(folders)} study folders ({', '.join(folders[:3])}...)"
    runs_dirs = sorted({str(Path(c.config.runs_dir).parent) for c in sweep.cells})
    hint = f"lpdt report --sweep {sweep.path}" + (f" runs_dir={runs_dirs[0]}"
                                                  if len(runs_dirs) == 1 and runs_dirs != ["runs"] else "")
    busy = sum("busy" in r for r in summaries.values())
    busy_note = f", {busy} skipped (another process was training them: run the sweep again later)" if busy else ""
    print(f"sweep {sweep.name}: {len(summaries) - busy} cell(s) run{busy_note}, {n_done} already done; results "
          f"under {where} ({hint})", flush=True)
    return out
