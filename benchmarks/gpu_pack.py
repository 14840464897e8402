"""What ``benchmarks/gpu_study.sh`` needs on a GPU machine that has no network, packed to fit its transfer limit.

    .venv/bin/python benchmarks/gpu_pack.py [--data data/cpu-study/cheetah_dir] [--split-mib 40]

A device call carries at most 64 MiB (repository included). SmolLM2-135M's GGUF is 94 MiB, 29 MiB of it
the token-embedding table, which lpdt drops anyway (the backbone takes RL token embeddings): so

- ``.gpu/lm0/smollm2-body.gguf.0`` and ``.gpu/lm1/smollm2-body.gguf.1``: the GGUF without
  ``token_embd.weight`` (every other tensor and all metadata byte-for-byte as quantised in the file),
  split in two; ``gpu_check.sh`` carries part 0 and leaves it in ``/tmp/lpdt-stage`` on the machine,
  ``gpu_study.sh`` carries part 1 and joins them (``.gpu/lm1/SHA256`` checks the join);
- ``.gpu/data/cheetah_dir``: the CPU study's Cheetah-dir expert and prompt datasets and the manifest
  (no SAC checkpoints, no medium data).

``.gpu/`` is git-ignored. Loading the body file, the missing token embedding is expected (see
``lpdt.models.backbones``).
"""

from __future__ import annotations

import argparse
import hashlib
import shutil
from collections.abc import Callable
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DROPPED = ("token_embd.weight",)


def body_gguf(src: Path, dst: Path, drop: Callable[[str], bool] = lambda name: name in DROPPED) -> None:
    """Copy the GGUF ``src`` to ``dst`` without the tensors ``drop`` names (metadata and the rest as they are)."""
    import gguf

    reader = gguf.GGUFReader(src)
    arch = reader.fields[gguf.Keys.General.ARCHITECTURE].contents()
    writer = gguf.GGUFWriter(dst, arch=arch, endianess=reader.endianess)
    for field in reader.fields.values():
        if field.name == gguf.Keys.General.ARCHITECTURE or field.name.startswith("GGUF."):
            continue  # written by GGUFWriter itself
        vtype = field.types[0]
        sub = field.types[-1] if vtype == gguf.GGUFValueType.ARRAY else None
        writer.add_key_value(field.name, field.contents(), vtype, sub_type=sub)
    kept = [t for t in reader.tensors if not drop(t.name)]
    for t in kept:
        writer.add_tensor_info(t.name, t.data.shape, t.data.dtype, t.data.nbytes, t.tensor_type)
    writer.write_header_to_file()
    writer.write_kv_data_to_file()
    writer.write_ti_data_to_file()
    for t in kept:
        writer.write_tensor_data(t.data, tensor_endianess=reader.endianess)
    writer.close()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", type=Path, default=ROOT / "data" / "cpu-study" / "cheetah_dir")
    ap.add_argument("--split-mib", type=int, default=40, help="size of part 0 (carried by gpu_check.sh)")
    args = ap.parse_args()
    from lpdt.models.backbones import resolve_lm

    src = resolve_lm("smollm2-135m")
    out = ROOT / ".gpu"
    shutil.rmtree(out, ignore_errors=True)
    (out / "lm0").mkdir(parents=True)
    (out / "lm1").mkdir()
    whole = out / "smollm2-body.gguf"
    body_gguf(Path(src.path_or_id) / src.gguf_file, whole)
    blob = whole.read_bytes()
    cut = args.split_mib * 2**20
    (out / "lm0" / "smollm2-body.gguf.0").write_bytes(blob[:cut])
    (out / "lm1" / "smollm2-body.gguf.1").write_bytes(blob[cut:])
    (out / "lm1" / "SHA256").write_text(f"{hashlib.sha256(blob).hexdigest()}  smollm2-body.gguf\n")
    whole.unlink()
    if not (args.data / "manifest.json").is_file():
        raise SystemExit(f"{args.data}: no Cheetah-dir datasets (collect them: lpdt collect -c "
                         "configs/cpu/cheetah_dir_data.yaml)")
    dst = out / "data" / "cheetah_dir"
    shutil.copytree(args.data, dst, ignore=shutil.ignore_patterns("sac", "*-medium-*", "*-mixed-*"))
    for p in sorted(out.rglob("*")):
        if p.is_file():
            print(f"{p.stat().st_size / 2**20:7.1f} MiB  {p.relative_to(ROOT)}")


if __name__ == "__main__":
    main()
