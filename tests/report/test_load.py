"""Corrupt, partial or missing files: one line naming the file, never a traceback; nothing skipped silently."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from lpdt.cli import main
from lpdt.report.load import load_runs
from tests.report.helpers import make_run


def test_each_unusable_file_is_one_line_naming_it(tmp_path: Path) -> None:
    make_run(tmp_path, "good", {"45": -8.0})
    bad = make_run(tmp_path, "torn", {"45": -8.0})
    (bad / "eval" / "last.json").write_text('{"run": "torn", "seeds": [')
    part = make_run(tmp_path, "partial", {"45": -8.0})
    (part / "eval" / "last.json").write_text(json.dumps({"run": "partial", "family": "point_robot"}))
    nan = make_run(tmp_path, "nan", {"45": -8.0})
    ev = json.loads((nan / "eval" / "last.json").read_text())
    ev["seeds"][0]["per_task"]["45"] = None
    (nan / "eval" / "last.json").write_text(json.dumps(ev))
    cfg = make_run(tmp_path, "badcfg", {"45": -8.0})
    (cfg / "config.yaml").write_text("train: [unclosed\n")
    key = make_run(tmp_path, "oldcfg", {"45": -8.0})
    (key / "config.yaml").write_text("train:\n  stepz: 3\n")
    nocfg = make_run(tmp_path, "nocfg", {"45": -8.0})
    (nocfg / "config.yaml").unlink()
    unev = make_run(tmp_path, "unevaluated", {"45": -8.0})
    (unev / "eval" / "last.json").rename(unev / "eval" / "last_select.json")
    met = make_run(tmp_path, "torn_metrics", {"45": -8.0}, seed=1)
    (met / "metrics.jsonl").write_text('{"step": 1, "loss": 1.0, "steps_per_s": 2.0}\n{"step": 2, "lo')
    (met / "params.json").write_text("{")

    got = load_runs([tmp_path, tmp_path / "missing"])
    assert sorted(r.name for r in got.runs) == ["good", "torn_metrics"]
    assert len(got.skipped) == 8 and all("\n" not in s for s in got.skipped)
    by = {next(n for n in ("torn", "partial", "nan", "badcfg", "oldcfg", "nocfg", "unevaluated", "missing")
               if f"/{n}" in s.split(":")[0]): s for s in got.skipped}
    assert by["torn"].startswith(f"{bad}/eval/last.json: not valid JSON") and "lpdt eval" in by["torn"]
    assert by["partial"].startswith(f"{part}/eval/last.json: key 'seeds' is missing")
    assert "seeds[0].per_task['45'] is not a finite number" in by["nan"]
    assert by["badcfg"].startswith(f"{cfg}/config.yaml: not valid YAML")
    assert by["oldcfg"].startswith(f"{key}/config.yaml: unknown config key 'train.stepz'")
    assert by["nocfg"].startswith(f"{nocfg}/config.yaml: missing")
    assert "not evaluated at checkpoint 'last' (it has last_select: pass --checkpoint)" in by["unevaluated"]
    assert by["missing"] == f"{tmp_path / 'missing'}: no such folder of runs"
    assert any("metrics.jsonl: 1 of 2 line(s) are not metric records" in n for n in got.notes)
    assert any("params.json: not valid JSON" in n for n in got.notes)
    rec = next(r for r in got.runs if r.name == "torn_metrics")
    assert [m["step"] for m in rec.metrics] == [1] and rec.params is None


def test_cli_lists_skipped_files_and_fails_only_when_nothing_is_reportable(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bad = make_run(tmp_path, "torn", {"45": -8.0})
    (bad / "eval" / "last.json").write_text("{")
    assert main(["report", "--runs-dir", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and err[0].startswith(f"skipped: {bad}/eval/last.json: not valid JSON")
    assert err[1].startswith("error: nothing to report under") and "Traceback" not in "".join(err)

    make_run(tmp_path, "good", {"45": -8.0})
    assert main(["report", "--runs-dir", str(tmp_path), "--table", "cells"]) == 0
    out, err = capsys.readouterr()
    assert err.strip() == f"skipped: {bad}/eval/last.json: not valid JSON (Expecting property name enclosed in " \
                          "double quotes at line 1, column 2); re-run `lpdt eval " + f"{bad}`"
    assert ("| prompt-dt | point_robot | expert, 1 | 0.0001, 10,000, 50,000 | 1 (0) | -8.00 ± 0.00 [-8.00, -8.00]† "
            "| n/a |") in out

    assert main(["report", "--runs-dir", str(tmp_path), "--json", "--reps", "50"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["cells"][0]["method"] == "prompt-dt" and rep["skipped"][0].startswith(str(bad))
    assert rep["bootstrap"] == {"reps": 50, "seed": 0, "level": 0.95, "method": "percentile"}
    assert main(["report", "--runs-dir", str(tmp_path), "--target", "nonsense"]) == 2
    assert "FAMILY=SCORE" in capsys.readouterr().err


def _set_digests(run: Path, train: list[str] | None = None, prompt: str | None = None) -> None:
    if train is not None:
        from lpdt.runs import RunInfo

        info = RunInfo(family="point_robot", obs_dim=2, act_dim=2, max_timestep=20, train_tasks=[0], rtg_scale=10.0,
                       action_high=[0.1, 0.1], norm={"mean": [0.0, 0.0], "std": [1.0, 1.0]}, data_digests=train)
        (run / "run.json").write_text(json.dumps(info.to_json()))
    if prompt is not None:
        ev = json.loads((run / "eval" / "last.json").read_text())
        ev["prompt_digest"] = prompt
        (run / "eval" / "last.json").write_text(json.dumps(ev))


def test_runs_on_data_collected_again_get_a_note_naming_them(tmp_path: Path) -> None:
    a, b = "a" * 64, "b" * 64
    _set_digests(make_run(tmp_path, "pdt0", {"45": -8.0}, seed=0), [a], "p" * 64)
    _set_digests(make_run(tmp_path, "pdt1", {"45": -8.0}, seed=1), [a], "p" * 64)
    _set_digests(make_run(tmp_path, "lpdt0", {"45": -9.0}, seed=2), [b], "q" * 64)
    _set_digests(make_run(tmp_path, "resumed", {"45": -9.0}, seed=3), [a, b], "p" * 64)
    make_run(tmp_path, "old", {"45": -9.0}, seed=4)  # no record: left out of the comparison
    _set_digests(make_run(tmp_path, "other_ratio", {"45": -9.0}, "train.ratio=0.5"), ["c" * 64])
    notes = load_runs([tmp_path]).notes
    train = [n for n in notes if "trained on 2 different collections" in n]
    assert len(train) == 1 and "aaaaaaaa: 2 run(s) (pdt0, pdt1)" in train[0]
    assert "bbbbbbbb: 2 run(s) (lpdt0, resumed)" in train[0] and "ratio 1.0" in train[0]
    assert "old" not in train[0] and "other_ratio" not in train[0]  # another ratio reads other data
    resumed = [n for n in notes if n.startswith("run resumed trained on 2 different datasets")]
    assert len(resumed) == 1 and "aaaaaaaa -> bbbbbbbb" in resumed[0]
    prompts = [n for n in notes if "evaluated with 2 different collections" in n]
    assert len(prompts) == 1 and "qqqqqqqq: 1 run(s) (lpdt0)" in prompts[0]
    assert "pppppppp: 3 run(s) (pdt0, pdt1, resumed)" in prompts[0]


def test_runs_on_one_collection_get_no_data_note(tmp_path: Path) -> None:
    a = "a" * 64
    _set_digests(make_run(tmp_path, "pdt0", {"45": -8.0}, seed=0), [a], "p" * 64)
    _set_digests(make_run(tmp_path, "lpdt0", {"45": -9.0}, seed=1), ["unknown", a], "p" * 64)  # resumed old run
    make_run(tmp_path, "old", {"45": -9.0}, seed=2)
    (tmp_path / "old" / "run.json").write_text("{not json")  # unreadable: no digest, no error
    notes = load_runs([tmp_path]).notes
    assert not [n for n in notes if "different collections" in n or "datasets" in n]
    # the run without a record beside those with one: the report says it cannot tell (the README's Intel-data caveat)
    (older,) = [n for n in notes if "older run(s) do not" in n]
    assert "2 run(s) record the collection they learnt from (aaaaaaaa) and 1 older run(s) do not (old)" in older
    assert "cannot tell whether they learnt from the same data" in older


def test_a_slow_report_stage_says_so_and_a_fast_one_is_silent(tmp_path: Path, monkeypatch) -> None:
    import lpdt.report.build as rb

    make_run(tmp_path, "r", {"45": -8.0})
    said: list[str] = []
    rb.build_report([tmp_path], reps=20, say=said.append)
    assert said == []
    monkeypatch.setattr(rb, "SLOW_STAGE_S", -1.0)  # every stage counts as slow
    rb.build_report([tmp_path], reps=20, say=said.append)
    assert said[0].startswith("report: reading 1 run(s) took ") and any("cells and their bootstrap" in s for s in said)
