"""Record the data digests of runs trained before run.json and eval files recorded them.

    python scripts/record_data_digests.py RUN [RUN ...] [--data-dir DIR]

For each run folder without ``data_digests`` in its run.json, the digest of the training episodes and prompt
sets now in its data folder (the run's ``data_dir``, or ``--data-dir``), and for each of its eval files without
a ``prompt_digest``, the digest of the test tasks' prompt sets there (``lpdt.data.storage.episodes_digest``,
as training and ``lpdt eval`` record them today). Use it only where the data are the ones the run learnt from
(collected before it started and not since): the script cannot know that, and says what it wrote. A run that
already has a digest is left as it is; every write is atomic.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from lpdt.config import replace
from lpdt.data.storage import episodes_digest, load_prompts
from lpdt.envs import family_from_config
from lpdt.errors import LpdtError
from lpdt.runs import read_run_config, read_run_info
from lpdt.train.loop import load_training_data
from lpdt.utils import atomic_write_json


def record(run_dir: Path, data_dir: str | None = None) -> list[str]:
    """Write the missing digests of one run; returns one line per file written (none when nothing was missing)."""
    cfg = read_run_config(run_dir)
    if data_dir is not None:
        cfg = replace(cfg, data_dir=data_dir)
    done: list[str] = []
    info = read_run_info(run_dir)
    if not info.data_digests:
        data = load_training_data(cfg)
        info.data_digests = [episodes_digest(data.episodes, data.prompts)]
        atomic_write_json(run_dir / "run.json", info.to_json())
        done.append(f"{run_dir / 'run.json'}: data_digests {info.data_digests[0][:12]} from {cfg.data_dir}")
    evals = sorted((run_dir / "eval").glob("*.json")) if (run_dir / "eval").is_dir() else []
    fam = family_from_config(cfg)
    for path in evals:
        ev = json.loads(path.read_text())
        if not isinstance(ev, dict) or "prompt_digest" in ev or not isinstance(ev.get("tasks"), list):
            continue
        ev["prompt_digest"] = episodes_digest(load_prompts(cfg.data_dir, fam, [int(t) for t in ev["tasks"]]))
        atomic_write_json(path, ev)
        done.append(f"{path}: prompt_digest {ev['prompt_digest'][:12]} from {cfg.data_dir}")
    return done


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("runs", nargs="+", type=Path, help="run folders (runs/<sweep>/<name>)")
    ap.add_argument("--data-dir", help="the data folder they trained on (default: each run's data_dir)")
    args = ap.parse_args(argv)
    for run in args.runs:
        try:
            lines = record(run, args.data_dir)
        except LpdtError as e:
            print(f"{run}: {e}", file=sys.stderr)
            return 1
        print("\n".join(lines) if lines else f"{run}: already recorded, nothing written")
    return 0


if __name__ == "__main__":
    sys.exit(main())
