"""The ``lpdt`` command: collect | train | eval | sweep | tune | report | demo | data | families | config.

Every command takes the same configuration: ``--config PRESET.yaml`` and then
``section.key=value`` overrides, e.g.::

    lpdt collect --config configs/cpu/point_robot.yaml collect.workers=2
    lpdt train   --config configs/cpu/point_robot.yaml model.reg=infonce train.seed=1
    lpdt eval    runs/point_robot_pdt_none_expert-r1.0_s0 eval.episodes=20
    lpdt report
    lpdt data info point_robot  # what a data folder holds (data verify | import | export: see `lpdt data -h`)
    lpdt config --fields [SECTION ...]   # every key (of SECTION: train, model.backbone, sweep ...), its default
                                         # and what it means
"""

from __future__ import annotations

import argparse
import os
import re
import sys
from pathlib import Path

from lpdt.errors import ConfigError, LpdtError

EPILOG = """config keys are documented by `lpdt config --fields`; presets live in configs/cpu/ (runs on a
laptop CPU) and configs/paper/ (the paper's settings, for a GPU)."""


#: which config sections each command reads (its --help lists their keys)
COMMAND_SECTIONS: dict[str, tuple[str, ...]] = {
    "collect": ("", "collect"),
    "train": ("", "model", "train", "eval"),
    "eval": ("eval",),
    "sweep": ("", "collect", "model", "train", "eval"),
    "tune": ("", "collect", "model", "train", "eval"),
    "demo": ("", "collect", "model", "train", "eval"),
    "config": ("", "collect", "model", "train", "eval"),
}
_TOP_KEYS_READ = {"collect": ("family", "family_tasks", "data_dir", "device"),
                  "eval": ("device",)}


def keys_help(command: str) -> str:
    """The ``--help`` epilog of a command: which config sections it reads and where their keys are described
    (``lpdt config --fields SECTION``), not the ~300 keys themselves."""
    from lpdt.config import describe_fields

    sections = COMMAND_SECTIONS.get(command, ())
    keys = [k for k, _, _ in describe_fields()
            if (k.split(".")[0] in sections if "." in k else
                ("" in sections and command not in _TOP_KEYS_READ) or k in _TOP_KEYS_READ.get(command, ()))]
    named = [s for s in sections if s] + (["sweep"] if command in ("sweep", "tune") else [])
    top = sorted(k for k in keys if "." not in k)
    lines = [f"config keys read by `lpdt {command}` (set as KEY=VALUE): {len(keys)} keys"
             + (f" in the sections {', '.join(named)}" if named else "")
             + (f" and the top-level {', '.join(top)}" if top else "") + ".",
             "Every key with its default, allowed values and meaning: lpdt config --fields "
             + (" ".join(named[:2]) if named else "top") + "  (any of: "
             + ", ".join(["top", *_field_sections()]) + ")."]
    return "\n".join(lines) + "\n\n" + EPILOG


def _field_sections() -> list[str]:
    """The sections ``lpdt config --fields SECTION`` takes: every dotted key's prefixes, and ``sweep``."""
    from lpdt.config import describe_fields

    out: dict[str, None] = {}
    for k, _, _ in describe_fields():
        parts = k.split(".")[:-1]
        for i in range(1, len(parts) + 1):
            out[".".join(parts[:i])] = None
    return [*out, "sweep"]


def field_rows(sections: list[str]) -> list[tuple[str, str, str, str]]:
    """``(key, default, allowed, doc)`` of every config key (and the ``sweep.*`` keys of ``lpdt sweep`` / ``lpdt
    tune``) under ``sections`` (``top``: the top-level keys; none: all); an unknown section is a ConfigError."""
    from lpdt.config import allowed, describe_fields
    from lpdt.sweep import SweepOptions

    rows = [(k, d, allowed(k), doc) for k, d, doc in describe_fields()]
    rows += [(k, d, "", doc) for k, d, doc in describe_fields(SweepOptions, "sweep.")]
    if not sections:
        return rows
    known = ["top", *_field_sections()]
    bad = [s for s in sections if s not in known]
    if bad:
        raise ConfigError(f"lpdt config --fields: no section {bad[0]!r}; sections: {', '.join(known)}")
    return [r for r in rows if any(("." not in r[0]) if s == "top" else r[0].startswith(s + ".") for s in sections)]


def _option_strings(parser: argparse.ArgumentParser) -> set[str]:
    """Every ``--flag`` the parser and its sub-commands accept (``train --eval``, ``--config``, ...)."""
    flags: set[str] = set()
    for action in parser._actions:
        flags.update(action.option_strings)
        if isinstance(action, argparse._SubParsersAction):
            for sub in action.choices.values():
                flags |= _option_strings(sub)
    return flags


def _hint_dashed_keys(argv: list[str], flags: set[str] = frozenset()) -> str | None:
    """A ``--train.steps 100`` style argument -> the hint toward ``train.steps=100``.

    Real flags of the parser (``flags``, e.g. ``lpdt train --eval``) are never mistaken for config keys.
    """
    from lpdt.config import describe_fields

    keys = {k for k, _, _ in describe_fields()}
    for i, tok in enumerate(argv):
        if tok.startswith("--"):
            key, _, val = tok[2:].partition("=")
            if tok.partition("=")[0] in flags:
                continue
            if key in keys or ("." in key and key.split(".")[0] in ("collect", "model", "train", "eval", "sweep")):
                val = val or (argv[i + 1] if i + 1 < len(argv) and "=" not in argv[i + 1] else "VALUE")
                return f"config keys are set as KEY=VALUE: write {key}={val} (not {tok} ...)"
    return None


_KEY_VALUE = re.compile(r"^[A-Za-z_][A-Za-z0-9_.]*=")
"""A ``section.key=value`` override (a path such as ``runs/a=b`` is not one)."""


def _parse(parser: argparse.ArgumentParser, argv: list[str] | None) -> argparse.Namespace:
    """``parser.parse_args``, but KEY=VALUE overrides (and ``lpdt data``'s family names) may stand anywhere on
    the line, after a flag too: ``lpdt train -c PRESET --eval eval.episodes=2``. They keep their order."""
    args, extras = parser.parse_known_args(argv)
    rest = []
    for tok in extras:
        if hasattr(args, "items") and not tok.startswith("-"):
            args.items = [*(args.items or []), tok]
        elif hasattr(args, "overrides") and _KEY_VALUE.match(tok):
            args.overrides = [*(args.overrides or []), tok]
        else:
            rest.append(tok)
    if rest:
        sub = parser
        for dest in ("command", "data_command"):
            action = next((a for a in sub._actions if isinstance(a, argparse._SubParsersAction)), None)
            if action is None or getattr(args, dest, None) not in action.choices:
                break
            sub = action.choices[getattr(args, dest)]
        sub.error(f"unrecognized arguments: {' '.join(rest)}")
    return args


def _add_config_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", "-c", metavar="PRESET", help="YAML preset (e.g. configs/cpu/point_robot.yaml)")
    p.add_argument("overrides", nargs="*", metavar="KEY=VALUE",
                   help="overrides of config keys, e.g. train.steps=200 model.reg=infonce family=point_robot")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="lpdt",
        description="Few-shot offline meta-RL with prompt decision transformers initialised from pre-trained "
        "language models (LPDT). Typical flow: collect -> train -> eval -> report.",
        epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--version", action="store_true", help="print the version and exit")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    p = sub.add_parser("collect", help="train SAC per task and write medium/expert/mixed datasets + prompts",
                       description="Train one Soft Actor-Critic agent per task (collect.backend=ensemble: all "
                       "tasks in one batched network; sb3: Stable-Baselines3 per task), roll out chosen "
                       "checkpoints into Minari datasets under DATA_DIR/<family>/ with a manifest. Re-running "
                       "skips finished tasks.", epilog=keys_help("collect"),
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    _add_config_args(p)

    p = sub.add_parser("train", help="train Prompt-DT / LPDT on the training tasks of a family",
                       description="Train on the family's training tasks from collected data. The run folder "
                       "runs/<name>/ holds the resolved config, metrics.jsonl and checkpoints.",
                       epilog=keys_help("train"), formatter_class=argparse.RawDescriptionHelpFormatter)
    _add_config_args(p)
    p.add_argument("--resume", metavar="RUN", help="continue the run folder RUN from its last checkpoint under "
                   "its own config (overrides may extend train.steps or change logging, eval.*, device, data_dir; "
                   "one that changes the run, or -c, is refused)")
    p.add_argument("--eval", action="store_true", help="evaluate on the test tasks when training ends")

    p = sub.add_parser("eval", help="evaluate a trained run on the unseen test tasks",
                       description="Batched rollouts of all test tasks x episodes, for each seed in eval.seeds; "
                       "results go to RUN/eval/<checkpoint>.json (with the step it evaluated). Settings other "
                       "than the run's own (its config's eval section: episodes, seeds, target ...) never replace "
                       "that file: they go to RUN/eval/<checkpoint>_<label>.json, eval.label= or one naming the "
                       "changed settings (eval.episodes=1 eval.seeds=[3] -> last_episodes1-seeds3.json).",
                       epilog=keys_help("eval"),
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("run", nargs="?", help="run folder (runs/<name>)")
    p.add_argument("--video", metavar="DIR", help="also write one GIF per test task of an evaluation episode "
                   "into DIR (MuJoCo off-screen: MUJOCO_GL=egl, set when unset; Point-robot: its 2-D path); "
                   "its results go to RUN/eval/<checkpoint>_video.json unless eval.label= names another file, "
                   "so a short video run (eval.episodes=1) never replaces the run's evaluation")
    p.add_argument("overrides", nargs="*", metavar="KEY=VALUE",
                   help="eval.* overrides, e.g. eval.episodes=5; device=...; data_dir=... where the run's data moved")

    p = sub.add_parser("sweep", help="run a grid of train + eval cells from a sweep file (resumable)",
                       description="Every combination of the sweep file's grid (methods × families × ratios × "
                       "qualities × seeds) is one run: train, then evaluate, under RUNS_DIR/<sweep name>/. "
                       "Re-running skips finished cells and resumes stopped ones; a cell whose saved config "
                       "differs is refused (an option newer than the run counts as its default; --list marks it "
                       "mismatch). data_dir= and runs_dir= move where cells read data and write runs, without "
                       "renaming a cell. A sweep file with include: [A.yaml, ...] is a sweep of other sweeps' "
                       "cells, each in its own study's folder (configs/sweeps/table1_cpu.yaml). "
                       "sweep.executor=process|serial|ray, sweep.workers=N, sweep.threads=N (torch threads a cell; "
                       "default OMP_NUM_THREADS, else the cores shared among the cells at once), "
                       "sweep.ray_address=ADDR set how cells run, sweep.only=KEY=VALUE[|VALUE][,KEY=VALUE] runs "
                       "(or --lists) just the matching cells; other KEY=VALUE apply to every cell. "
                       "Sweep files: configs/sweeps/.", epilog=keys_help("sweep"),
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--config", "-c", metavar="SWEEP", required=True, help="sweep file (configs/sweeps/*.yaml)")
    p.add_argument("overrides", nargs="*", metavar="KEY=VALUE", help="sweep.* keys, or config keys for every cell")
    p.add_argument("--list", action="store_true",
                   help="print the cells, their state and what each left is estimated to cost; run nothing")

    p = sub.add_parser("tune", help="one tuning budget for every method: run a tuning sweep, pick each one's setting",
                       description="A sweep file with a tune: section (configs/sweeps/tune_*.yaml; lpdt.tune) trains "
                       "every cell of its grid at every setting of tune.grid, each scored by an evaluation the "
                       "report never shows: held-out training tasks (train.holdout, eval.tasks=holdout) on families "
                       "whose test tasks are not training tasks, evaluation seeds disjoint from the reported ones "
                       "(tune.seeds) on the others (Cheetah-dir). Then, per method x family x data, the setting with "
                       "the best mean score over training seeds is picked, and every score and pick is written to "
                       "RUNS_DIR/<sweep name>/tune.json (a study sweep's tuned: FILE runs each cell at its pick). "
                       "Resumable like lpdt sweep; KEY=VALUE as for lpdt sweep.", epilog=keys_help("tune"),
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--config", "-c", metavar="SWEEP", required=True, help="tuning sweep file (with a tune: section)")
    p.add_argument("overrides", nargs="*", metavar="KEY=VALUE", help="sweep.* keys, or config keys for every cell")
    p.add_argument("--pick", action="store_true",
                   help="train nothing: pick from the cells already done (groups with cells left are not picked)")
    p.add_argument("--out", metavar="FILE", help="where to write the picks (default: RUNS_DIR/<sweep name>/tune.json)")

    p = sub.add_parser("report", help="tables, statistics and plots of every evaluated run",
                       description="Collect RUNS_DIR/*/eval/<checkpoint>.json. Runs equal but for the training "
                       "seed form one cell: mean ± std and a 95% bootstrap CI over training seeds. Tables: every "
                       "cell, the paper's Table 1 (families x methods, beside the paper's own numbers) and Table 3 "
                       "(data ratios x methods), rliable-style aggregates of normalised scores (IQM, mean, "
                       "probability of improvement over Prompt-DT) and the compute table (Table 7). Files that "
                       "cannot be used are listed on stderr; the exit status is non-zero only when nothing is "
                       "reportable.")
    p.add_argument("--runs-dir", nargs="+", metavar="DIR",
                   help="folders of runs (or run folders) to report (default: runs)")
    p.add_argument("--sweep", metavar="SWEEP",
                   help="report exactly the cells of this sweep file (configs/sweeps/*.yaml; a sweep of sweeps such "
                   "as table1_cpu.yaml spans studies), read under their runs folders; with runs_dir=DIR (e.g. "
                   "results, the committed small files) under DIR instead")
    p.add_argument("overrides", nargs="*", metavar="KEY=VALUE",
                   help="runs_dir=DIR: the same as --runs-dir DIR (the only config key a report reads)")
    p.add_argument("--checkpoint", default="last", help="which evaluation to report (default: last; e.g. last_select)")
    p.add_argument("--format", choices=("markdown", "latex"), default="markdown")
    p.add_argument("--table", choices=("1", "3", "7", "agg", "cells", "budget", "all"), default="all",
                   help="1: families x methods, the paper's numbers and the full-data aggregates; 3: data ratios x "
                   "methods; 7: compute; agg: aggregates (IQM, mean, P(> Prompt-DT)); cells: every cell; budget: "
                   "return against training steps (runs with eval.steps); "
                   "all (default). Only what the tables show is computed (profiles: --plots, --json)")
    p.add_argument("--plots", metavar="DIR", help="also write PNG plots into DIR")
    p.add_argument("--json", action="store_true", help="print the whole report as JSON instead of tables")
    p.add_argument("--reps", type=int, default=2000, help="bootstrap resamples (default: 2000)")
    p.add_argument("--bootstrap-seed", type=int, default=0, help="RNG seed of every bootstrap (default: 0)")
    p.add_argument("--target", action="append", default=[], metavar="FAMILY=SCORE",
                   help="score whose training time the compute table reports (default: Prompt-DT's final score)")

    p = sub.add_parser("demo", help="the whole pipeline on Point-robot, offline, in minutes",
                       description="Collect Point-robot data, train Prompt-DT and LPDT (SmolLM2-135M, first "
                       "layer, LoRA, classifier) on the same data and budget, evaluate both on the 5 unseen tasks "
                       "and print them beside a random policy and the behaviour data's own return.",
                       epilog=keys_help("demo"), formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", default="demo_out", help="folder for the demo's data and runs (default: demo_out)")
    p.add_argument("--no-lpdt", action="store_true", help="train Prompt-DT only (skip LPDT; a few minutes faster)")
    _add_config_args(p)

    _add_data_parser(sub)
    sub.add_parser("families", help="list the task families")
    p = sub.add_parser("config", help="print the resolved config (or, with --fields, every key)")
    _add_config_args(p)
    p.add_argument("--fields", action="store_true",
                   help="list every key with its default, allowed values and meaning; words after it name sections "
                   "(lpdt config --fields train model.backbone sweep)")
    return parser


def _add_data_parser(sub: argparse._SubParsersAction) -> None:
    """``lpdt data info | verify | import | export`` (logic in lpdt.data.inspect / importers / export)."""
    p = sub.add_parser("data", help="inspect, verify, import and export datasets",
                       description="Datasets under DATA_DIR (data_dir=... overrides it, as for every command).")
    dsub = p.add_subparsers(dest="data_command", metavar="ACTION", required=True)
    items = {"nargs": "*", "metavar": "FAMILY|KEY=VALUE",
             "help": "family names (default: every family under data_dir) and overrides, e.g. data_dir=data2"}
    q = dsub.add_parser("info", help="tasks, episodes, returns, checkpoints, ratio sizes, references, provenance")
    q.add_argument("items", **items)
    q.add_argument("--json", action="store_true", help="print JSON (for scripts)")
    q.add_argument("--config", "-c", metavar="PRESET", help="YAML preset (for data_dir)")
    q = dsub.add_parser("verify", help="check every dataset against the manifest (sha256, shapes); changes nothing",
                        description="One line per missing, corrupt or mis-shaped dataset; exit status 1 when "
                        "anything is wrong.")
    q.add_argument("items", **items)
    q.add_argument("--config", "-c", metavar="PRESET", help="YAML preset (for data_dir)")
    q = dsub.add_parser("import", help="Meta-DT / Prompt-DT pickles or an npz export -> lpdt datasets",
                        description="Writes ordinary lpdt Minari datasets + manifest under data_dir, so train and "
                        "eval work unchanged. Unpickling runs code: only import pickles you trust. Layouts: see "
                        "lpdt.data.importers.")
    q.add_argument("format", choices=("metadt", "promptdt", "npz"))
    q.add_argument("dir", help="Meta-DT's datasets/<Env>, Prompt-DT's data/<env>, or an `lpdt data export` folder")
    q.add_argument("overrides", nargs="*", metavar="KEY=VALUE",
                   help="family=... (required), family_tasks=... (e.g. Meta-DT's task_goals.npy), data_dir=...")
    q.add_argument("--quality", help="dataset quality of the files (default: expert; npz: every quality)")
    q.add_argument("--goals", metavar="FILE", help="metadt: the task file (default: found beside the data)")
    q.add_argument("--env", help="promptdt: the environment prefix of the file names when DIR holds several")
    q.add_argument("--tasks-dir", metavar="DIR", help="promptdt: Prompt-DT's config/<env> folder, to check the "
                   "task parameters")
    q.add_argument("--config", "-c", metavar="PRESET", help="YAML preset (family, data_dir)")
    q = dsub.add_parser("export", help="plain arrays per task and quality for tools that do not read Minari")
    q.add_argument("dir", help="output folder (gets <family>/task-07-expert.npz ... and export.json)")
    q.add_argument("items", **items)
    q.add_argument("--format", choices=("npz",), default="npz")
    q.add_argument("--quality", action="append", help="only this quality (repeatable; default: all + prompt)")
    q.add_argument("--config", "-c", metavar="PRESET", help="YAML preset (for data_dir)")


def _cmd_data(args: argparse.Namespace) -> int:
    """Run one ``lpdt data`` action; returns the exit status (verify: 1 when anything is wrong)."""
    import json
    import warnings

    from lpdt.config import make_config
    from lpdt.data import inspect as di
    from lpdt.errors import ConfigError, DataError

    items = getattr(args, "items", None) or []
    overrides = [i for i in items if "=" in i] + list(getattr(args, "overrides", None) or [])
    cfg = make_config(args.config, overrides)
    if args.data_command == "import":
        from lpdt.data.importers import import_dir
        from lpdt.envs import family_from_config

        if not args.config and not any(o.startswith("family=") for o in overrides):
            raise ConfigError("`lpdt data import` needs the family of the data: add family=<name> (see `lpdt "
                              "families`), and family_tasks=<task file> when the data uses other tasks")
        fam = family_from_config(cfg)
        with warnings.catch_warnings():  # "warning: ..." lines (unpickling runs code; unchecked tasks)
            warnings.simplefilter("always", UserWarning)
            warnings.showwarning = lambda message, *a, **k: print(f"warning: {message}", file=sys.stderr)
            res = import_dir(args.format, args.dir, cfg.data_dir, fam, args.quality,
                             goals_file=args.goals, env=args.env, tasks_dir=args.tasks_dir)
        n_eps = sum(n for _, _, n in res["datasets"])
        print(f"imported {len(res['datasets'])} datasets ({n_eps} episodes) of {len(res['tasks'])} tasks into "
              f"{cfg.data_dir} (family {cfg.family}); references of {len(res['references'])} tasks in the manifest")
        return 0
    names = [i for i in items if "=" not in i]
    if any(o.startswith("family=") for o in overrides):
        names.append(cfg.family)
    explicit = bool(names)
    names = list(dict.fromkeys(names)) or di.find_families(cfg.data_dir)
    if not names and (args.data_command != "verify" or not di.family_dirs_without_manifest(cfg.data_dir)):
        raise DataError(f"no datasets (no <family>/manifest.json) under {cfg.data_dir!r}; make them with "
                        "`lpdt collect` or `lpdt data import`, or point data_dir=... at them")
    if args.data_command == "info":
        summaries = {n: di.family_summary(cfg.data_dir, n) for n in names}  # --json: {family: summary}
        print(json.dumps(summaries, indent=2, sort_keys=True) if args.json
              else "\n\n".join(di.format_summary(s) for s in summaries.values()))
        return 0
    if args.data_command == "export":
        from lpdt.data.export import export_family

        for n in names:
            out = export_family(cfg.data_dir, n, args.dir, args.format, args.quality)
            print(f"exported {n} to {out}")
        return 0
    checked, problems = 0, []
    for n in names:
        k, p = di.verify_family(cfg.data_dir, n)
        checked, problems = checked + k, problems + p
    if not explicit:
        problems += [f"{d}: datasets without a manifest; re-run the collection or import that made them"
                     for d in di.family_dirs_without_manifest(cfg.data_dir)]
    for line in problems:
        print(line)
    fams = f"{len(names)} famil{'y' if len(names) == 1 else 'ies'}"
    print(f"{'FAILED' if problems else 'ok'}: {checked} datasets of {fams} checked, {len(problems)} problem(s)")
    return 1 if problems else 0


def _cmd_config(args: argparse.Namespace) -> None:
    import yaml

    from lpdt.config import make_config, to_dict

    if args.fields:  # `lpdt config --fields [SECTION ...]`: the words without "=" name sections
        bad = [o for o in args.overrides if "=" in o]
        if bad:
            raise ConfigError(f"lpdt config --fields takes section names (train, model.backbone, sweep ...), not "
                              f"overrides: {', '.join(bad)}")
        for key, default, rule, doc in field_rows(list(args.overrides)):
            print(f"{key} = {default}" + (f"  [{rule}]" if rule else "") + f"\n    {doc}")
        return
    from lpdt.envs import check_family_name

    cfg = make_config(args.config, args.overrides)
    check_family_name(cfg.family)
    print(yaml.safe_dump(to_dict(cfg), sort_keys=False), end="")


def _cmd_families() -> None:
    from lpdt.envs import get_family, list_families

    for name in list_families():
        if "*" in name:
            print(f"{name:14s} any Meta-World ML1 task, e.g. ml1/pick-place-v3 (needs lpdt[metaworld])")
            continue
        try:
            f = get_family(name)
            print(f"{name:14s} obs {f.obs_dim:3d}  act {f.act_dim}  steps {f.max_episode_steps:4d}  "
                  f"train {len(f.train_tasks)} / test {len(f.test_tasks)} tasks")
        except ImportError as e:
            print(f"{name:14s} (unavailable: {e})")


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    hint = _hint_dashed_keys(list(sys.argv[1:] if argv is None else argv), _option_strings(parser))
    if hint:
        print(f"error: {hint}", file=sys.stderr)
        return 2
    args = _parse(parser, argv)
    if args.version:
        import lpdt

        print(f"lpdt {lpdt.__version__}")
        return 0
    if args.command is None:
        parser.print_help()
        return 0
    os.environ.setdefault("TOKENIZERS_PARALLELISM", "false")
    try:
        if args.command == "config":
            _cmd_config(args)
        elif args.command == "families":
            _cmd_families()
        elif args.command == "collect":
            from lpdt.collect.pipeline import collect
            from lpdt.config import make_config

            collect(make_config(args.config, args.overrides))
        elif args.command == "train":
            from lpdt.config import make_config
            from lpdt.train.loop import resume_config, train

            if args.resume and args.config:
                raise LpdtError(f"`lpdt train --resume {args.resume}` continues the run under the config it was "
                                f"trained with, so -c {args.config} would be ignored: drop -c (overrides such as "
                                "train.steps=N still apply), or drop --resume to train a new run from the preset")
            if args.resume:
                cfg = resume_config(args.resume, args.overrides)
            else:
                cfg = make_config(args.config, args.overrides)
            run_dir = train(cfg, resume=bool(args.resume))
            print(f"run saved in {run_dir}")
            if args.eval:
                from lpdt.eval.evaluate import evaluate_steps
                from lpdt.runs import read_run_config

                _eval(run_dir, [])
                evaluate_steps(run_dir, read_run_config(run_dir), device=cfg.device)  # eval.steps, if any
        elif args.command == "eval":
            run, overrides = _eval_target(args)
            _eval(run, overrides, video=args.video)
        elif args.command == "sweep":
            from lpdt.sweep import cell_status, load_sweep, run_sweep, select_cells

            sweep = load_sweep(args.config, args.overrides)
            if args.list:
                from lpdt.report.compute import fmt_duration
                from lpdt.sweep import estimate_costs, neighbour_runs

                cells = select_cells(sweep)
                status = {c.run_dir: cell_status(c) for c in cells}
                costs = estimate_costs(cells, {d: s for d, (s, _) in status.items()}, neighbour_runs(cells),
                                       neighbour_runs(cells, siblings=True))
                for c in cells:
                    state, why = status[c.run_dir]
                    est = costs.get(c.run_dir)
                    cost = "" if state == "done" else \
                        ("  (no estimate: no finished cell of its method or backbone)" if est is None else
                         f"  (~{fmt_duration(est[0])}, from {est[1]})")
                    print(f"{state:8s} {c.run_dir}{cost}" + (f"\n         {why}" if why else ""))
                left = [c for c in cells if status[c.run_dir][0] != "done"]
                known = [costs[c.run_dir][0] for c in left if costs.get(c.run_dir)]
                unknown = f", {len(left) - len(known)} without an estimate" if len(known) < len(left) else ""
                print(f"{len(cells) - len(left)} of {len(cells)} cells done; {len(left)} left, estimated "
                      f"{sum(known) / 3600:.1f} process-hours for {len(known)} of them (as the finished cells ran: "
                      f"their machine and load){unknown}")
            else:
                run_sweep(sweep)
        elif args.command == "tune":
            _tune(args)
        elif args.command == "report":
            _report(args)
        elif args.command == "data":
            return _cmd_data(args)
        elif args.command == "demo":
            from lpdt.demo import run_demo

            run_demo(args.out, args.config, args.overrides, with_lpdt=not args.no_lpdt)
    except LpdtError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # output piped into e.g. `head`, which closed early: not an error of ours
        sys.stderr = open(os.devnull, "w")  # noqa: SIM115 - keep Python's exit-time flush quiet
        return 0
    return 0


def _report(args: argparse.Namespace) -> None:
    import json

    from lpdt.errors import ConfigError
    from lpdt.report.build import NothingToReport, build_report, needs, parse_targets, render, to_json

    runs_dirs = list(args.runs_dir or [])
    for o in args.overrides:
        key, eq, value = o.partition("=")
        if key.strip() != "runs_dir" or not eq:
            raise ConfigError(f"`lpdt report` takes only runs_dir=DIR (or --runs-dir DIR), got {o!r}; its other "
                              "options are flags (lpdt report -h)")
        runs_dirs.append(value)
    if args.sweep:
        runs_dirs = _sweep_run_dirs(args.sweep, runs_dirs)
    targets = parse_targets(args.target)
    from lpdt.envs import check_family_name

    for fam in targets:
        check_family_name(fam, what="--target family")
    try:
        rep = build_report(runs_dirs or ["runs"], args.checkpoint, reps=args.reps, seed=args.bootstrap_seed,
                           targets=targets, plots=args.plots, say=lambda line: print(line, file=sys.stderr, flush=True),
                           **needs(args.table, json=args.json, plots=args.plots is not None))
    except NothingToReport as e:
        for line in e.skipped:
            print(f"skipped: {line}", file=sys.stderr)
        raise
    for line in rep.skipped:
        print(f"skipped: {line}", file=sys.stderr)
    print(json.dumps(to_json(rep), indent=1) if args.json else render(rep, args.format, args.table), end="")


def _tune(args: argparse.Namespace) -> None:
    """``lpdt tune``: run a tuning sweep's cells (unless ``--pick``), then pick each group's setting."""
    from lpdt.sweep import cell_status, cell_value, load_sweep, run_sweep, select_cells
    from lpdt.tune import eval_score, group_of, pick, picks_table, write_picks

    sweep = load_sweep(args.config, args.overrides)
    if sweep.tune is None:
        raise ConfigError(f"{args.config} has no tune: section, so it picks nothing; run it with `lpdt sweep -c "
                          f"{args.config}`, or add tune: {{grid: {{train.lr: [1e-4, 3e-4, 1e-3]}}}} (lpdt.tune)")
    if not args.pick:
        run_sweep(sweep)
    rows = []
    for c in select_cells(sweep):
        state, _ = cell_status(c)
        score = eval_score(c.run_dir, c.config.eval.checkpoint) if state == "done" else None
        rows.append({"group": group_of(c, sweep.tune.keys, cell_value),
                     "setting": {k: c.values[k] for k in sweep.tune.keys}, "seed": c.config.train.seed,
                     "score": score})
    groups = pick(rows, sweep.tune)
    out = Path(args.out) if args.out else Path(sweep.cells[0].config.runs_dir) / "tune.json"
    write_picks(out, sweep.name, str(args.config), sweep.tune, groups)
    print(picks_table(groups, sweep.tune))
    left = sum(g["missing"] for g in groups)
    print(f"\n{sum(g['pick'] is not None for g in groups)} of {len(groups)} groups picked"
          + (f"; {left} cell(s) not done (lpdt tune -c {args.config} trains them)" if left else "")
          + f"; written to {out}")


def _sweep_run_dirs(sweep_file: str, runs_dirs: list[str]) -> list[str]:
    """The run folders of a sweep's (selected) cells that are done (under ``runs_dirs[0]`` when given); how many
    are not, and any folder that holds another config or a damaged file, is said on stderr. Refuses several
    runs folders (a sweep's cells have one place each)."""
    from lpdt.errors import ConfigError
    from lpdt.sweep import cell_status, load_sweep, select_cells

    if len(runs_dirs) > 1:
        raise ConfigError(f"--sweep takes one runs_dir=DIR at most (the folder its cells' runs are under, e.g. "
                          f"results), got {len(runs_dirs)}: {', '.join(runs_dirs)}")
    sweep = load_sweep(sweep_file, [f"runs_dir={runs_dirs[0]}"] if runs_dirs else [])
    cells = select_cells(sweep)
    found = []
    for c in cells:
        state, why = cell_status(c)
        if state == "done":
            found.append(str(c.run_dir))
        elif state in ("mismatch", "damaged"):
            print(f"skipped: {why}", file=sys.stderr)
    if len(found) < len(cells):
        print(f"note: {len(cells) - len(found)} of the {len(cells)} cells of sweep {sweep.name} are not done"
              f"{' under ' + runs_dirs[0] if runs_dirs else ''} (lpdt sweep -c {sweep_file} --list)", file=sys.stderr)
    if not found:
        where = f" under {runs_dirs[0]}" if runs_dirs else ""
        raise ConfigError(f"no cell of sweep {sweep.name} is done{where}: run `lpdt sweep -c {sweep_file}` "
                          "first, or pass runs_dir=results for the committed results")
    return found


def _eval_target(args: argparse.Namespace) -> tuple[Path, list[str]]:
    """``lpdt eval``'s run folder and overrides, in any order on the line; no run folder: what to type."""
    items = [t for t in (args.run, *args.overrides) if t is not None]
    overrides = [t for t in items if _KEY_VALUE.match(t)]
    runs = [t for t in items if not _KEY_VALUE.match(t)]
    if len(runs) == 1:
        return Path(runs[0]), overrides
    if runs:
        raise LpdtError(f"`lpdt eval` evaluates one run folder at a time, got {', '.join(runs)}")
    found = sorted(str(p.parent) for pat in ("*/config.yaml", "*/*/config.yaml") for p in Path("runs").glob(pat))
    raise LpdtError("`lpdt eval` needs the run folder to evaluate: lpdt eval runs/<name> [eval.episodes=5 ...]"
                    + (f", e.g. lpdt eval {found[0]} ({len(found)} run folder(s) under runs/)" if found
                       else " (`lpdt train` makes one)"))


def _eval(run_dir: Path, overrides: list[str], video: str | None = None) -> None:
    if video is not None:  # headless MuJoCo rendering; chosen before anything imports mujoco
        os.environ.setdefault("MUJOCO_GL", "egl")
        os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])
    from lpdt.config import make_config, saved_run_config
    from lpdt.errors import DataError
    from lpdt.eval.evaluate import evaluate_run
    from lpdt.runs import read_saved_config

    if not (run_dir / "config.yaml").is_file():
        raise DataError(f"{str(run_dir)!r} is not a run folder (no config.yaml); `lpdt train` makes one")
    bad = [o for o in overrides if not o.startswith(("eval.", "device=", "data_dir="))]
    if bad:
        raise LpdtError(f"`lpdt eval` takes only eval.*, device= and data_dir= overrides, got {', '.join(bad)}")
    if video is not None and not any(o.startswith("eval.label=") for o in overrides):
        overrides = [*overrides, "eval.label=video"]  # a short video run never replaces the run's evaluation
    cfg = make_config(base=saved_run_config(read_saved_config(run_dir)),
                      overrides=overrides)
    from lpdt.data.layout import family_dir

    if not family_dir(cfg.data_dir, cfg.family).is_dir():
        moved = any(o.startswith("data_dir=") for o in overrides)
        raise DataError(f"no {cfg.family} data under {cfg.data_dir!r} (the prompts of the test tasks come from it): "
                        + ("check data_dir=..." if moved else f"if the run's data moved, point at it with "
                           f"`lpdt eval {run_dir} data_dir=NEW`; else collect it with `lpdt collect -c "
                           f"{run_dir / 'config.yaml'}`"))
    res = evaluate_run(run_dir, cfg.eval, data_dir=cfg.data_dir, device=cfg.device, video=video, progress=True)
    print(f"{res['run']}: return {res['mean']:.2f} ± {res['std']:.2f} over seeds {list(cfg.eval.seeds)} "
          f"on tasks {res['tasks']} ({res['episodes']} episodes each)")
    for path in res.get("video", []):
        print(f"video: {path}")
    if res.get("video_note"):
        print(res["video_note"], file=sys.stderr)
    if res["prompt"] == "select":
        print(f"prompt selection used {res['online_episodes_used']} online episodes")


if __name__ == "__main__":
    sys.exit(main())
