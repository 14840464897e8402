"""Shared helpers: the one atomic-write implementation."""

from __future__ import annotations

from pathlib import Path

import pytest

from lpdt.utils import atomic_path, atomic_write_file, atomic_write_json, atomic_write_text


def test_atomic_path_replaces_whole_files_and_leaves_nothing_on_error(tmp_path: Path) -> None:
    target = tmp_path / "sub" / "f.bin"
    atomic_write_file(target, lambda tmp: tmp.write_bytes(b"one"))
    assert target.read_bytes() == b"one"
    with pytest.raises(RuntimeError, match="crash"), atomic_path(target) as tmp:
        tmp.write_bytes(b"half")
        raise RuntimeError("crash mid-write")
    assert target.read_bytes() == b"one"  # the old content survives
    assert sorted(p.name for p in target.parent.iterdir()) == ["f.bin"]  # no temporary file left
    atomic_write_text(tmp_path / "t.txt", "héllo\n")
    assert (tmp_path / "t.txt").read_text(encoding="utf-8") == "héllo\n"
    atomic_write_json(tmp_path / "j.json", {"b": 1, "a": [1, 2]})
    assert (tmp_path / "j.json").read_text() == '{\n  "a": [\n    1,\n    2\n  ],\n  "b": 1\n}\n'


def test_no_other_module_writes_files_with_its_own_mkstemp() -> None:
    src = Path(__file__).resolve().parents[1] / "src" / "lpdt"
    users = sorted(str(p.relative_to(src)) for p in src.rglob("*.py") if "mkstemp" in p.read_text())
    assert users == ["utils.py"]
