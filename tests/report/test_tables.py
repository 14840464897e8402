"""Paper-shaped tables: best bold / second underlined, Table 1 and Table 3 shapes, markdown and LaTeX."""

from __future__ import annotations

from pathlib import Path

from lpdt.report.cells import build_cells
from lpdt.report.load import load_runs
from lpdt.report.tables import Entry, cells_table, latex, latex_escape, mark_best, markdown, table1, table3
from tests.report.helpers import LPDT_CLS, make_run


def test_mark_best_and_second_with_ties() -> None:
    es = [Entry(mean=3.0), Entry(mean=5.0), Entry(mean=5.0), Entry(mean=1.0), Entry(text="–")]
    mark_best(es)
    assert [e.mark for e in es] == ["second", "best", "best", "", ""]
    one = [Entry(mean=-2.0)]
    mark_best(one)
    assert one[0].mark == "best"


def _grid(runs: Path) -> list:
    # point_robot: prompt-dt -8 / lpdt-classifier -6 (3 seeds each); cheetah_vel: prompt-dt -50 (one seed),
    # lpdt-classifier -60, plus a ratio-0.5 cell of prompt-dt on point_robot
    for s in range(3):
        make_run(runs, f"pr_pdt_{s}", {"45": -8.0 - s + 1}, seed=s)
        make_run(runs, f"pr_lpdt_{s}", {"45": -6.0}, *LPDT_CLS, seed=s)
        make_run(runs, f"cv_lpdt_{s}", {"45": -60.0}, "family=cheetah_vel", *LPDT_CLS, seed=s)
        make_run(runs, f"pr_pdt_half_{s}", {"45": -9.0}, "train.ratio=0.5", seed=s)
    make_run(runs, "cv_pdt_0", {"45": -50.0}, "family=cheetah_vel", seed=0)
    return build_cells(load_runs([runs]).runs, reps=300)


def test_table1_is_methods_by_families_on_full_data(tmp_path: Path) -> None:
    (t,) = table1(_grid(tmp_path))
    assert t.header == ["method", "cheetah_vel", "point_robot"]  # the paper's column order
    assert [row[0].text for row in t.rows] == ["prompt-dt", "lpdt-classifier"]  # Prompt-DT first
    (pdt_cv, pdt_pr), (lpdt_cv, lpdt_pr) = [row[1:] for row in t.rows]
    assert (pdt_cv.mean, pdt_cv.mark, pdt_cv.few) == (-50.0, "best", True)
    assert (lpdt_cv.mean, lpdt_cv.mark) == (-60.0, "second")
    assert (pdt_pr.mean, pdt_pr.mark, lpdt_pr.mark) == (-8.0, "second", "best")
    md = markdown([t])
    assert "| prompt-dt | **-50.00 ± 0.00** [-50.00, -50.00]† | <u>-8.00 ± 0.82</u> [" in md
    assert "† fewer than 3 training seeds" in md
    tex = latex([t])
    assert r"\textbf{-50.00 $\pm$ 0.00} {\scriptsize [-50.00, -50.00]}$^\dagger$" in tex
    assert r"\underline{-60.00 $\pm$ 0.00}" in tex and r"method & cheetah\_vel & point\_robot \\" in tex
    assert tex.count(r"\begin{tabular}{lcc}") == 1


def test_table3_is_methods_by_ratios_per_family(tmp_path: Path) -> None:
    tabs = {t.title: t for t in table3(_grid(tmp_path))}
    t = tabs["Table 3: return by data ratio (point_robot, expert data)"]
    assert t.header == ["method", "ratio 1", "ratio 0.5"]
    rows = {row[0].text: row[1:] for row in t.rows}
    assert rows["prompt-dt"][0].mean == -8.0 and rows["prompt-dt"][1].mean == -9.0
    assert rows["lpdt-classifier"][1].text == "–" and rows["prompt-dt"][1].mark == "best"
    assert "Table 3: return by data ratio (cheetah_vel, expert data)" in tabs


def test_cells_table_lists_every_cell_with_seeds_and_notes(tmp_path: Path) -> None:
    t = cells_table(_grid(tmp_path))
    assert len(t.rows) == 5
    md = markdown([t])
    assert ("| prompt-dt | point_robot | expert, 0.5 | 0.0001, 10,000, 50,000 | 3 (0, 1, 2) | -9.00 ± 0.00 "
            "[-9.00, -9.00] | n/a |") in md
    assert "prompt-dt on cheetah_vel (expert, 1): only 1 training seed (< 3)" in md
    assert "no reference returns in its eval file" in md


def test_every_cell_row_says_the_lr_warm_up_and_steps_it_trained_with(tmp_path: Path) -> None:
    for s in range(2):  # a tuned setting (lr, warm-up) and the LM's own lr
        make_run(tmp_path, f"t_{s}", {"45": -7.0}, "train.lr=0.0003", "train.lm_lr=0.001", "train.warmup_steps=200",
                 "train.steps=3000", seed=s)
    (row,) = cells_table(build_cells(load_runs([tmp_path]).runs, reps=50)).rows
    assert row[3].text == "0.0003 (LM 0.001), 200, 3,000"


def test_latex_escape() -> None:
    assert latex_escape("a_b & 5% #1 ±") == r"a\_b \& 5\% \#1 $\pm$"


def test_the_paper_table1_is_printed_whole_with_its_own_highlights_and_ours_in_its_shape(tmp_path: Path) -> None:
    """The paper's Table 1 as it prints it: all nine rows in its order, its five columns under its names, its
    own best / second best (not re-ranked among the rows we have: LPDT-Rein-Classifier stays best on Cheetah-dir);
    ours in the same row and column order beside it, marked among ours."""
    from lpdt.report.paper import PAPER_TABLE1
    from lpdt.report.tables import paper_table1, table1_paper_order

    cells = _grid(tmp_path)
    t = paper_table1(cells)
    assert t.header == ["Method", "Cheetah-dir", "Cheetah-vel", "Ant-dir", "Point-robot", "MW Reach-v2"]
    assert [row[0].text for row in t.rows] == ["Prompt-DT", "Prompt-Rein", "CORRO", "CSRO", "Meta-DT",
                                               "LPDT-Classifier", "LPDT-InfoNCE", "LPDT-Rein-Classifier",
                                               "LPDT-Rein-InfoNCE"]
    rows = {row[0].text: row[1:] for row in t.rows}
    assert (rows["Prompt-DT"][1].mean, rows["Prompt-DT"][1].std) == PAPER_TABLE1["prompt-dt"]["cheetah_vel"]
    assert rows["LPDT-Rein-Classifier"][0].mark == "best" and rows["LPDT-Classifier"][0].mark == "second"
    assert rows["Meta-DT"][1].mark == "best" and rows["LPDT-Classifier"][1].mark == "second"
    assert rows["LPDT-Rein-Classifier"][4].mark == "best" and rows["Prompt-Rein"][4].mark == "second"
    assert rows["CORRO"][4].text == "–" and rows["Prompt-DT"][1].ci is None
    # every mark the paper prints is its column's best / second over all nine rows
    for j in range(5):
        vals = sorted((r[j].mean for r in rows.values() if r[j].mean is not None), reverse=True)
        assert {r[j].mark: r[j].mean for r in rows.values() if r[j].mark} == {"best": vals[0], "second": vals[1]}
    assert any("paper rows not in our table: Prompt-Rein, CORRO, CSRO, Meta-DT" in n for n in t.notes)
    (ours,) = table1_paper_order(cells)
    assert ours.header == ["Method", "Cheetah-vel", "Point-robot"]
    assert [row[0].text for row in ours.rows] == ["Prompt-DT", "LPDT-Classifier"]
    assert (ours.rows[1][1].mean, ours.rows[1][1].mark) == (-60.0, "second")
    assert "| LPDT-Classifier | <u>-60.00 ± 0.00</u>" in markdown([ours])


def test_report_table1_brings_the_paper_and_the_full_data_aggregates(tmp_path: Path) -> None:
    from lpdt.report.build import build_report, needs, render
    from tests.report.helpers import refs

    r = refs({"45": -20.0}, {"45": 0.0})  # normalised scores, so that the aggregates have rows
    for s in range(2):
        make_run(tmp_path, f"pdt_{s}", {"45": -8.0 - s}, seed=s, references=r)
        make_run(tmp_path, f"lpdt_{s}", {"45": -6.0 - s}, *LPDT_CLS, seed=s, references=r)
        make_run(tmp_path, f"half_{s}", {"45": -9.0}, "train.ratio=0.5", seed=s, references=r)
    assert needs("1") == {"aggregates": True, "profiles": False}
    assert needs("3") == {"aggregates": False, "profiles": False}
    assert needs("3", json=True) == {"aggregates": True, "profiles": True}
    rep = build_report([tmp_path], reps=100, **needs("1"))
    assert rep.agg is not None and rep.agg.profiles == {}  # the profiles are not computed for tables
    text = render(rep, "markdown", "1")
    titles = [ln for ln in text.splitlines() if ln.startswith("**")]
    assert titles[:2] == ["**Table 1: return on the test tasks (expert data, ratio 1.0)**",
                          "**Table 1 as published (the paper's numbers)**"]
    assert "**Aggregates over families and seeds (rliable)**" in titles
    agg_part = text.split("**Aggregates over families and seeds (rliable)**")[1]
    assert "ratio 0.5" not in agg_part.split("\n\n- ")[0]  # Table 1's aggregates: the full data only
    assert build_report([tmp_path], reps=100, **needs("3")).agg is None
