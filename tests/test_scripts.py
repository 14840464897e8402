"""scripts/: the export of a study's small result files."""

from __future__ import annotations

import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_export_copies_the_small_files_of_evaluated_runs_only(tmp_path: Path) -> None:
    runs = tmp_path / "runs"
    done, busy = runs / "a_s0", runs / "b_s0"
    for run in (done, busy):
        (run / "checkpoints" / "step_00000002").mkdir(parents=True)
        (run / "checkpoints" / "step_00000002" / "model.safetensors").write_bytes(b"weights")
        for f in ("config.yaml", "run.json", "params.json", "metrics.jsonl"):
            (run / f).write_text(f"{run.name} {f}")
    (done / "eval").mkdir()
    (done / "eval" / "last.json").write_text("{}")
    (done / "eval" / "last_target1500.json").write_text("{}")
    out = subprocess.run(["bash", str(ROOT / "scripts" / "export_results.sh"), str(runs), str(tmp_path / "res")],
                         capture_output=True, text=True, check=True).stdout
    assert "1 evaluated run(s)" in out and "1 not evaluated" in out
    got = sorted(str(p.relative_to(tmp_path / "res")) for p in (tmp_path / "res").rglob("*") if p.is_file())
    assert got == ["a_s0/config.yaml", "a_s0/eval/last.json", "a_s0/eval/last_target1500.json",
                   "a_s0/metrics.jsonl", "a_s0/params.json", "a_s0/run.json"]
    assert (tmp_path / "res" / "a_s0" / "config.yaml").read_text() == "a_s0 config.yaml"
    bad = subprocess.run(["bash", str(ROOT / "scripts" / "export_results.sh"), str(tmp_path / "nope"), "x"],
                         capture_output=True, text=True)
    assert bad.returncode == 2 and "no runs folder" in bad.stderr
