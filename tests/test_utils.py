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


@pytest.mark.parametrize("umask", [0o022, 0o077, 0o002])
def test_atomic_writes_respect_the_umask_as_open_and_mkdir_would(tmp_path: Path, umask: int) -> None:
    import os
    import stat

    from lpdt.utils import atomic_dir

    old = os.umask(umask)
    try:
        atomic_write_json(tmp_path / "a.json", {"x": 1})
        atomic_write_text(tmp_path / "b.txt", "b")
        with atomic_dir(tmp_path / "d") as d:
            (d / "inner").write_text("i")
        (tmp_path / "plain.txt").write_text("p")  # what open() gives under this umask
        os.mkdir(tmp_path / "plain_dir")
    finally:
        os.umask(old)

    def mode(p: Path) -> int:
        return stat.S_IMODE(p.stat().st_mode)

    assert mode(tmp_path / "a.json") == mode(tmp_path / "b.txt") == mode(tmp_path / "plain.txt") == 0o666 & ~umask
    assert mode(tmp_path / "d") == mode(tmp_path / "plain_dir") == 0o777 & ~umask


def test_exclusive_lock_refuses_or_waits_for_another_holder_and_is_reentrant_in_a_thread(tmp_path: Path) -> None:
    """Held by another process: ``wait=False`` raises LockHeld naming its pid; once that process is gone the lock is
    free (the kernel drops it). In one thread a nested lock of the same path passes through; another thread of the
    same process is refused as another process is."""
    import os
    import threading

    from lpdt.utils import LockHeld, exclusive_lock
    from tests.conftest import lock_held_elsewhere

    path = tmp_path / "x.lock"
    with lock_held_elsewhere(path) as pid:
        with pytest.raises(LockHeld, match=f"pid {pid} on "):
            with exclusive_lock(path, wait=False):
                pass
    with exclusive_lock(path, wait=False):  # the holder was killed: free
        assert path.read_text().startswith(f"pid {os.getpid()} on ")
        with exclusive_lock(path, wait=False):  # re-entrant in this thread
            pass
        seen: list[BaseException] = []

        def other() -> None:
            try:
                with exclusive_lock(path, wait=False):
                    pass
            except LockHeld as e:
                seen.append(e)

        t = threading.Thread(target=other)
        t.start()
        t.join(30)
        assert len(seen) == 1
    with exclusive_lock(path, wait=False):  # released by the outer block
        pass
