import json

from lpdt.report.tables import collect_results, group_rows, latex_table, markdown_table


def _write(runs, name, mean, std=0.5, seeds=3):
    d = runs / name / "eval"
    d.mkdir(parents=True)
    (d / "last.json").write_text(json.dumps({"run": name, "family": "point_robot", "mean": mean, "std": std,
                                             "seeds": [{}] * seeds}))


def test_rows_group_training_seeds(tmp_path):
    _write(tmp_path, "pr_pdt_s0", -10.0)
    _write(tmp_path, "pr_pdt_s1", -12.0)
    _write(tmp_path, "pr_lpdt_s0", -8.0, std=0.25)
    rows = {r["name"]: r for r in group_rows(collect_results(tmp_path))}
    assert rows["pr_pdt"]["mean"] == -11.0 and rows["pr_pdt"]["std"] == 1.0 and rows["pr_pdt"]["over"] == "train seeds"
    assert rows["pr_lpdt"]["std"] == 0.25 and rows["pr_lpdt"]["over"] == "eval seeds"
    md = markdown_table(list(rows.values()))
    assert "| pr_pdt | point_robot | -11.00 ± 1.00 | 2 (train seeds) |" in md
    assert r"pr\_pdt & point\_robot & $-11.00 \pm 1.00$" in latex_table(list(rows.values()))
