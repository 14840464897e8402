"""Checkpoints: safetensors tensors + JSON metadata, written atomically (docs/design.md, §3).

A checkpoint holds what cannot be rebuilt from the config: every *trainable*
parameter (LoRA adapters, new embeddings, heads, regulariser; the whole
backbone when it trains) and the buffers of the new layers. The frozen weights
of a pre-trained LM are not copied — loading rebuilds the model from its
config (which reloads the LM, or re-draws a seeded random init) and then checks
that exactly the frozen tensors were left to the rebuild.

Layout of ``runs/<name>/checkpoints/step_00000100/``::

    model.safetensors    trainable parameters + non-backbone buffers
    optim.safetensors    AdamW state tensors and the torch RNG states (CPU, and each CUDA device)
    meta.json            step, optimiser param groups, scheduler and sampler RNG state

A run killed mid-save leaves a hidden ``.step_*.tmp`` folder (never read); the next start or
resume of the run removes it (:func:`remove_stale_tmp`).
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any

import torch
from safetensors import SafetensorError
from safetensors.torch import load_file, save_file
from torch import nn

from lpdt.errors import DataError
from lpdt.utils import atomic_dir, atomic_write_json

REBUILT_PREFIXES: tuple[str, ...] = ("backbone.", "prompt_embed.lm.")
"""Modules whose *frozen* tensors are rebuilt from the config instead of stored: the backbone,
and the frozen LM of the Text-Embedding ablation (``methods/dt/text_embed.py``)."""


def checkpoint_state(model: nn.Module) -> dict[str, torch.Tensor]:
    """The tensors a checkpoint stores (see module docstring)."""
    trainable = {n for n, p in model.named_parameters() if p.requires_grad}
    out = {}
    for k, v in model.state_dict().items():
        if k in trainable or not k.startswith(REBUILT_PREFIXES):
            out[k] = v.detach().cpu().contiguous()
    return out


def _flatten_optim(opt: torch.optim.Optimizer) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
    sd = opt.state_dict()
    tensors: dict[str, torch.Tensor] = {}
    scalars: dict[str, dict[str, Any]] = {}
    for pid, st in sd["state"].items():
        for k, v in st.items():
            if torch.is_tensor(v):
                tensors[f"state.{pid}.{k}"] = v.detach().cpu().contiguous()
            else:
                scalars.setdefault(str(pid), {})[k] = v
    return tensors, {"param_groups": sd["param_groups"], "scalars": scalars}


def _unflatten_optim(tensors: dict[str, torch.Tensor], meta: dict[str, Any]) -> dict[str, Any]:
    state: dict[int, dict[str, Any]] = {}
    for key, v in tensors.items():
        if key.startswith("state."):
            _, pid, name = key.split(".", 2)
            state.setdefault(int(pid), {})[name] = v
    for pid, sc in meta.get("scalars", {}).items():
        state.setdefault(int(pid), {}).update(sc)
    return {"state": state, "param_groups": meta["param_groups"]}


def step_dir(run_dir: Path, step: int) -> Path:
    return Path(run_dir) / "checkpoints" / f"step_{step:08d}"


def save_checkpoint(
    run_dir: Path, step: int, model: nn.Module, optimizer: torch.optim.Optimizer | None = None,
    scheduler: Any = None, extra: dict[str, Any] | None = None,
) -> Path:
    """Write ``step_<step>/`` atomically and point ``checkpoints/last.json`` at it."""
    final = step_dir(run_dir, step)
    with atomic_dir(final) as tmp:
        save_file(checkpoint_state(model), str(tmp / "model.safetensors"), metadata={"step": str(step)})
        meta: dict[str, Any] = {"step": step, **(extra or {})}
        if optimizer is not None:
            tensors, ometa = _flatten_optim(optimizer)
            tensors["rng.torch_cpu"] = torch.get_rng_state()
            if torch.cuda.is_available() and torch.cuda.is_initialized():
                for i, st in enumerate(torch.cuda.get_rng_state_all()):
                    tensors[f"rng.torch_cuda{i}"] = st
            save_file(tensors, str(tmp / "optim.safetensors"))
            meta["optimizer"] = ometa
        if scheduler is not None:
            meta["scheduler"] = scheduler.state_dict()
        (tmp / "meta.json").write_text(json.dumps(meta, indent=1, default=_json_default))
    atomic_write_json(Path(run_dir) / "checkpoints" / "last.json", {"step": step, "path": final.name})
    return final


def _json_default(o: Any) -> Any:
    if isinstance(o, (set, tuple)):
        return list(o)
    raise TypeError(f"not JSON serialisable: {type(o)}")


def saved_steps(run_dir: Path) -> list[int]:
    """The steps of the checkpoint folders ``checkpoints/step_*`` that hold a model file, ascending."""
    ck = Path(run_dir) / "checkpoints"
    out = []
    for p in ck.glob("step_*") if ck.is_dir() else []:
        num = p.name.removeprefix("step_")
        if num.isdigit() and (p / "model.safetensors").is_file():
            out.append(int(num))
    return sorted(out)


def _other_steps_hint(run_dir: Path, bad: int | None = None) -> str:
    """What to do when a run's checkpoint cannot be used: the other saved steps to evaluate, or resume from."""
    run_dir = Path(run_dir)
    steps = [s for s in saved_steps(run_dir) if s != bad]
    if not (run_dir / "config.yaml").is_file():  # a stage's folder (e.g. worldmodel/): no eval.checkpoint there
        return f"delete {run_dir / 'checkpoints'} to train that stage again"
    if not steps:
        return "no other checkpoint is saved: delete the run folder and train it again"
    s = steps[-1]
    pointer = json.dumps({"step": s, "path": step_dir(run_dir, s).name})
    return (f"evaluate {'a' if bad is None else 'another'} saved step with eval.checkpoint={s} "
            f"(saved: {', '.join(map(str, steps))}); "
            f"to resume from it, write {pointer} into {run_dir / 'checkpoints' / 'last.json'}")


def checkpoint_step(run_dir: Path) -> int:
    """The step ``checkpoints/last.json`` points at (a DataError naming the file when it is damaged)."""
    return int(find_checkpoint(run_dir).name.removeprefix("step_"))


def _no_checkpoint(run_dir: Path) -> str:
    """Why a run has no checkpoint to read, and what to do: train it, or, for a run that was trained (its metrics
    or evaluations are here) but whose checkpoints are not (a copy of its small files, as under ``results/``),
    read the run where it was trained or train it again."""
    logged = [ln for ln in (run_dir / "metrics.jsonl").read_text().splitlines() if ln.strip()] \
        if (run_dir / "metrics.jsonl").is_file() else []
    evals = sorted(p.name for p in (run_dir / "eval").glob("*.json")) if (run_dir / "eval").is_dir() else []
    if not logged and not evals:
        return f"run {str(run_dir)!r} has no checkpoint yet; train it with `lpdt train`"
    what = " and ".join(x for x in (f"metrics.jsonl logs {len(logged)} record(s)" if logged else "",
                                     f"eval/ holds {', '.join(evals[:3])}" if evals else "") if x)
    return (f"run {str(run_dir)!r} was trained ({what}) but its checkpoints are not in this folder (a copy of a "
            "run's small files, as under results/, keeps none): evaluate the run folder it was trained in, or train "
            f"it again into a runs folder (`lpdt train -c {run_dir / 'config.yaml'} runs_dir=runs`, or its sweep)")


def find_checkpoint(run_dir: Path, which: str | int = "last") -> Path:
    """The folder of checkpoint ``which`` (``last`` or a step number).

    A damaged ``last.json`` (torn, garbled, pointing at a folder that is gone) is a DataError naming it and
    the saved steps that are left.
    """
    ck = Path(run_dir) / "checkpoints"
    if str(which) == "last":
        ptr = ck / "last.json"
        if not ptr.is_file():
            raise DataError(_no_checkpoint(Path(run_dir)))
        try:
            rec = json.loads(ptr.read_text())
            name = rec["path"]
            if not isinstance(name, str) or "/" in name or not name.startswith("step_"):
                raise ValueError(f"'path' is {name!r}")
        except (json.JSONDecodeError, UnicodeDecodeError, OSError) as e:
            raise DataError(f"{ptr} is damaged (not valid JSON: {e}); {_other_steps_hint(run_dir)}") from None
        except (KeyError, TypeError, ValueError) as e:
            raise DataError(f"{ptr} is damaged (no checkpoint folder in it: {e}); "
                            f"{_other_steps_hint(run_dir)}") from None
        if not (ck / name).is_dir():
            raise DataError(f"{ptr} points at {name}, which is gone; {_other_steps_hint(run_dir)}")
        return ck / name
    try:
        step = int(which)
    except ValueError:
        raise DataError(f"checkpoint {which!r}: use `last` or a step number") from None
    path = step_dir(run_dir, step)
    if not path.is_dir():
        have = sorted(p.name for p in ck.glob("step_*")) if ck.is_dir() else []
        raise DataError(
            f"checkpoint step {which} not found in {str(run_dir)!r}; available: {', '.join(have) or 'none'}"
        )
    return path


def _step_of(ckpt: Path) -> int | None:
    num = Path(ckpt).name.removeprefix("step_")
    return int(num) if num.isdigit() else None


def load_model_state(model: nn.Module, ckpt: Path) -> None:
    """Load a checkpoint's tensors; only frozen backbone tensors may be left to the rebuild."""
    try:
        state = load_file(str(Path(ckpt) / "model.safetensors"))
    except (SafetensorError, OSError, ValueError) as e:
        raise DataError(f"checkpoint {str(ckpt)!r} is unreadable ({str(e).splitlines()[0] if str(e) else e!r}); "
                        f"{_other_steps_hint(Path(ckpt).parent.parent, _step_of(ckpt))}") from None
    missing, unexpected = model.load_state_dict(state, strict=False)
    trainable = {n for n, p in model.named_parameters() if p.requires_grad}
    bad_missing = [k for k in missing if k in trainable or not k.startswith(REBUILT_PREFIXES)]
    if unexpected or bad_missing:
        raise DataError(
            f"checkpoint {str(ckpt)!r} does not match the model built from its config "
            f"(missing {bad_missing[:5]}, unexpected {list(unexpected)[:5]}); was it made by another lpdt version?"
        )


def remove_stale_tmp(run_dir: Path) -> list[Path]:
    """Delete half-written checkpoint folders (``.step_*.tmp``, ``.step_*.old``) a kill left behind.

    Call only from the process that owns the run (a start or resume of it). Returns what was removed.
    """
    ck = Path(run_dir) / "checkpoints"
    stale = sorted([*ck.glob(".step_*.tmp"), *ck.glob(".step_*.old"), *ck.glob(".last.json.*.tmp")]) \
        if ck.is_dir() else []
    for p in stale:
        if p.is_dir():
            shutil.rmtree(p, ignore_errors=True)
        else:
            p.unlink(missing_ok=True)
    return stale


def load_training_state(
    ckpt: Path, optimizer: torch.optim.Optimizer, scheduler: Any, device: torch.device | str | None = None
) -> dict[str, Any]:
    """Restore optimiser, scheduler and torch RNGs (CPU; CUDA when training on CUDA); return the metadata."""
    try:
        meta = json.loads((Path(ckpt) / "meta.json").read_text())
        tensors = load_file(str(Path(ckpt) / "optim.safetensors"))
        if not isinstance(meta, dict) or "optimizer" not in meta or "rng.torch_cpu" not in tensors:
            raise ValueError("no optimiser state in it")
    except (json.JSONDecodeError, UnicodeDecodeError, SafetensorError, OSError, ValueError) as e:
        raise DataError(f"checkpoint {str(ckpt)!r} cannot be resumed: its training state is unreadable "
                        f"({str(e).splitlines()[0] if str(e) else e!r}); "
                        f"{_other_steps_hint(Path(ckpt).parent.parent, _step_of(ckpt))}") from None
    torch.set_rng_state(tensors.pop("rng.torch_cpu"))
    cuda = {int(k.removeprefix("rng.torch_cuda")): tensors.pop(k)
            for k in list(tensors) if k.startswith("rng.torch_cuda")}
    if cuda and device is not None and torch.device(device).type == "cuda" and torch.cuda.is_available():
        for i, st in sorted(cuda.items()):
            if i < torch.cuda.device_count():
                torch.cuda.set_rng_state(st, i)
    saved = len(meta["optimizer"]["param_groups"])
    if saved != len(optimizer.param_groups):  # e.g. a run begun before AdamW had decay / no-decay groups
        raise DataError(
            f"checkpoint {ckpt} holds {saved} optimiser parameter groups but this lpdt makes "
            f"{len(optimizer.param_groups)} (decay / no-decay per learning rate): it was written by an older "
            "lpdt; evaluate it as it is, or continue it with the lpdt version that wrote it"
        )
    optimizer.load_state_dict(_unflatten_optim(tensors, meta["optimizer"]))
    if scheduler is not None and "scheduler" in meta:
        scheduler.load_state_dict(meta["scheduler"])
    return meta


def torch_rng_states() -> tuple[torch.Tensor, list[torch.Tensor] | None]:
    """The CPU and (when present) CUDA RNG states: :func:`load_training_state` overwrites both, so a stage that
    reloads its own checkpoint inside another stage's run saves them first and restores them after."""
    return torch.get_rng_state(), (torch.cuda.get_rng_state_all() if torch.cuda.is_available() else None)


def restore_torch_rngs(states: tuple[torch.Tensor, list[torch.Tensor] | None]) -> None:
    """Put back what :func:`torch_rng_states` returned."""
    torch.set_rng_state(states[0])
    if states[1] is not None:
        torch.cuda.set_rng_state_all(states[1])
