"""Small shared helpers: seeding, devices, atomic file writes, code version."""

from __future__ import annotations

import hashlib
import json
import os
import random
import shutil
import socket
import subprocess
import tempfile
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import torch

import lpdt
from lpdt.errors import ConfigError


def seed_everything(seed: int) -> None:
    """Seed Python, NumPy and torch (CPU and CUDA) with one number."""
    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)


def glibc() -> Any:
    """The C library as a ``ctypes`` handle on Linux/glibc (for ``mallopt``, ``malloc_trim``); else None."""
    import sys

    if not sys.platform.startswith("linux"):
        return None
    try:
        import ctypes

        return ctypes.CDLL("libc.so.6")
    except OSError:
        return None


def release_freed_memory() -> None:
    """Linux/glibc: hand the heap's free pages back to the OS (``malloc_trim(0)``); elsewhere nothing.

    Closed Meta-World envs (~21 MiB each) leave their memory free inside the heap, where glibc keeps
    it (and collection workers raise its trim threshold on purpose, ``lpdt.collect.jobs``): a
    rollout that closes one group of envs and opens the next would otherwise climb to the
    high-water mark of every group (measured: Reach collection, docs/results.md).
    """
    libc = glibc()
    if libc is not None and hasattr(libc, "malloc_trim"):
        libc.malloc_trim(0)


def resolve_device(name: str) -> torch.device:
    """``auto`` -> CUDA when available, else CPU; ``cuda`` without a GPU is a clear error."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name == "cuda" and not torch.cuda.is_available():
        raise ConfigError("device=cuda was asked for but no CUDA GPU is visible; use device=cpu or device=auto")
    return torch.device(name)


def cpu_flags() -> set[str]:
    """The CPU's feature flags (``/proc/cpuinfo``'s ``flags`` line; empty where there is none, e.g. macOS)."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("flags"):
                return set(line.partition(":")[2].split())
    except OSError:
        pass
    return set()


def cpu_has_fast_bf16() -> bool:
    """Whether this CPU multiplies bf16 in hardware (``avx512_bf16`` or ``amx_bf16``): there bf16 autocast is
    fast (a 2-layer LPDT step 2.2x fp32 on the AMD family-26 VM, results/roofline/); elsewhere torch emulates it
    and it is ~20x slower than fp32 (the AVX2-only VM, results/depth-probe/)."""
    return bool(cpu_flags() & {"avx512_bf16", "amx_bf16"})


def resolve_amp(amp: str, device_type: str) -> str:
    """The precision ``train.amp`` means on this device: ``bf16`` (autocast) or ``none`` (float32).

    ``auto``: bf16 on CUDA, none on CPU; ``fast``: bf16 where it is fast (CUDA, or a CPU with
    :func:`cpu_has_fast_bf16`), none elsewhere; ``bf16`` and ``none`` as they say.
    """
    if amp in ("bf16", "none"):
        return amp
    if amp == "auto":
        return "bf16" if device_type == "cuda" else "none"
    if amp == "fast":
        return "bf16" if device_type == "cuda" or cpu_has_fast_bf16() else "none"
    raise ConfigError(f"train.amp={amp!r} is not one of auto, fast, bf16, none")


def bf16_autocast(amp: str, device_type: str) -> torch.autocast | None:
    """bf16 autocast where ``train.amp=amp`` resolves to bf16 on ``device_type`` (:func:`resolve_amp`), else None:
    the one rule every learner's training step follows (a fresh object per use)."""
    return torch.autocast(device_type, dtype=torch.bfloat16) if resolve_amp(amp, device_type) == "bf16" else None


def device_name(device: torch.device | str) -> str:
    """``cpu``, or ``cuda:0 (NVIDIA H100 80GB HBM3)``: the device and, for a GPU, its model (for reports)."""
    dev = torch.device(device)
    if dev.type == "cuda" and torch.cuda.is_available():
        idx = dev.index if dev.index is not None else torch.cuda.current_device()
        return f"cuda:{idx} ({torch.cuda.get_device_name(idx)})"
    return str(dev)


def current_umask() -> int:
    """The process's umask (read by setting it and putting it back: POSIX has no other way)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


@contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temporary file path beside ``path``; on success it is synced and renamed onto ``path``.

    The block writes the whole file to the yielded path (with any writer: ``save_file(t, tmp)``,
    ``open(tmp, "w")`` ...). Readers see either the old file or the complete new one; on error
    the temporary file is removed and ``path`` is left as it was.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, name = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    os.close(fd)
    tmp = Path(name)
    try:
        yield tmp
        with open(tmp, "rb") as f:
            os.fsync(f.fileno())
        os.chmod(tmp, 0o666 & ~current_umask())  # mkstemp makes it 0600: give it the mode open() would
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def atomic_write_file(path: str | Path, writer: Callable[[Path], Any]) -> None:
    """``writer(tmp)`` writes the whole file to ``tmp``, which then atomically becomes ``path``."""
    with atomic_path(path) as tmp:
        writer(tmp)


def atomic_write_text(path: str | Path, text: str) -> None:
    """Write a text file so that readers see either the old or the whole new content."""
    atomic_write_file(path, lambda tmp: tmp.write_text(text, encoding="utf-8"))


def atomic_write_json(path: str | Path, obj: Any) -> None:
    """Write ``obj`` as indented, key-sorted JSON (plus a newline) atomically."""
    atomic_write_text(path, json.dumps(obj, indent=2, sort_keys=True) + "\n")


class LockHeld(RuntimeError):
    """:func:`exclusive_lock` with ``wait=False`` found the lock held; ``holder`` says by whom (pid, host, since)."""

    def __init__(self, path: Path, holder: str) -> None:
        super().__init__(f"{path} is held by {holder}")
        self.path, self.holder = path, holder


_HELD_LOCKS = threading.local()
"""``.paths``: the lock files this thread holds now (:func:`exclusive_lock` is re-entrant within a thread)."""


@contextmanager
def exclusive_lock(path: str | Path, wait: bool = True,
                   on_wait: Callable[[str], None] | None = None) -> Iterator[None]:
    """Hold an exclusive lock on the file ``path`` (``fcntl.flock``) for the block; the file says who holds it.

    Held by another process: ``wait=True`` calls ``on_wait(holder)`` and blocks until it is free; ``wait=False``
    raises :class:`LockHeld`. Re-entrant within one thread (a nested lock of a path this thread holds passes
    through), so a sweep's cell and the training it calls can both take a run's lock; another thread of the
    same process waits (or raises) as another process does. Written by hand because
    the standard library's ``flock`` is all it needs and the kernel drops the lock when its holder dies, so a
    killed process never leaves a stale one. Where ``fcntl`` is missing (Windows) there is no lock.
    """
    path = Path(path)
    key = str(path.resolve())
    try:
        import fcntl
    except ImportError:  # pragma: no cover - Windows
        yield
        return
    held: set[str] = _HELD_LOCKS.__dict__.setdefault("paths", set())
    if key in held:
        yield
        return
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "a+") as f:
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            f.seek(0)
            holder = f.read().strip() or "another process"
            if not wait:
                raise LockHeld(path, holder) from None
            if on_wait is not None:
                on_wait(holder)
            fcntl.flock(f, fcntl.LOCK_EX)
        held.add(key)
        try:
            f.seek(0)
            f.truncate()
            f.write(f"pid {os.getpid()} on {socket.gethostname()}, since {time.strftime('%Y-%m-%d %H:%M:%S')}\n")
            f.flush()
            yield
        finally:
            held.discard(key)
            fcntl.flock(f, fcntl.LOCK_UN)


@contextmanager
def atomic_dir(final: str | Path) -> Iterator[Path]:
    """Yield a temporary folder beside ``final``; rename it into place only on success.

    An existing ``final`` is replaced as a whole. On error the temporary folder is removed,
    so a crash never leaves a half-written checkpoint or dataset where a reader looks.
    """
    final = Path(final)
    final.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=final.parent, prefix=f".{final.name}.", suffix=".tmp"))
    try:
        yield tmp
        os.chmod(tmp, 0o777 & ~current_umask())  # mkdtemp makes it 0700: give it the mode mkdir() would
        if final.exists():
            old = final.with_name(f".{final.name}.old")
            shutil.rmtree(old, ignore_errors=True)
            os.replace(final, old)
            os.replace(tmp, final)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(tmp, final)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def code_version() -> dict[str, str]:
    """lpdt version and, when run from a git checkout, the commit (provenance for manifests)."""
    out = {"lpdt": lpdt.__version__}
    try:
        root = Path(__file__).resolve().parents[2]
        sha = subprocess.run(
            ["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True, timeout=5
        ).stdout.strip()
        if sha:
            out["git_commit"] = sha
    except (OSError, subprocess.SubprocessError):
        pass
    return out


def sha256_file(path: str | Path) -> str:
    """Hex sha256 of a file, read in 1 MiB blocks."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()
