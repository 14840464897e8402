"""The run folder's readers."""

from __future__ import annotations

from lpdt.runs import read_metrics


def test_read_metrics_skips_a_garbled_line_anywhere_and_reads_on(tmp_path):
    p = tmp_path / "metrics.jsonl"
    p.write_text('{"step": 1, "loss": 1.0}\n'
                 '{"step": 2, "lo\n'            # a garbled line in the middle (a disk hiccup, a bad merge)
                 '{"step": 3, "loss": 3.0}\n'
                 "not json\n[1]\n"              # not a record
                 '{"step": "x"}\n'              # a record without a whole step
                 '{"step": 4}\n'
                 '{"step": 5, "lo')             # a torn last line (a kill mid-write)
    assert [r["step"] for r in read_metrics(p)] == [1, 3, 4]
    assert read_metrics(tmp_path / "absent.jsonl") == []
