"""Checkpoints: state dicts and the run's config as JSON, written atomically, read with ``weights_only=True``."""

from __future__ import annotations

import json
from pathlib import Path

import torch

from graspeval.files import atomic_write

__all__ = ["CHECKPOINT_FORMAT", "CheckpointError", "load_checkpoint", "load_weights_only", "model_from_checkpoint",
           "save_checkpoint"]

CHECKPOINT_FORMAT = "uvgrasp-checkpoint-1"
ERR_UNSAFE = ("{path}: refused: the file holds more than tensors and plain values (it would run code when "
              "unpickled); uvmodel reads checkpoints with torch.load(weights_only=True) only ({reason})")
ERR_NOT_CHECKPOINT = "{path}: not a uvmodel checkpoint: {reason}"


class CheckpointError(ValueError):
    """A checkpoint that cannot be used: missing, unsafe, of another format or another network."""


def load_weights_only(path: str | Path):
    """``torch.load(path, map_location="cpu", weights_only=True)`` with errors that name the file."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: no such file")
    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001 - torch raises UnpicklingError, RuntimeError, EOFError ...
        text = str(exc)
        # torch names the refused global ("unsupported GLOBAL posix.system ..."); any other failure is a bad file
        lines = [ln.strip() for ln in text.splitlines() if "GLOBAL" in ln or "Unsupported global" in ln]
        if lines:
            raise CheckpointError(ERR_UNSAFE.format(path=path, reason=lines[0][:200])) from None
        detail = [ln.strip() for ln in text.splitlines() if ln.strip() and "Weights only load failed" not in ln
                  and "file an issue" not in ln and "Check the documentation" not in ln]
        reason = detail[0] if detail else type(exc).__name__
        raise CheckpointError(ERR_NOT_CHECKPOINT.format(path=path, reason=reason[:200])) from None


def save_checkpoint(path: str | Path, *, kind: str, config: dict, model: dict, **extra) -> Path:
    """Write {format, kind, config (JSON text), model (state dict), **extra} atomically.

    Args:
        kind: the network ("rgb2uv", "graspvae", ...). config: JSON-ready dict (network, preset, data).
        model: the model's state dict. extra: optimiser state, counters (tensors, numbers, strings only).
    """
    payload = {"format": CHECKPOINT_FORMAT, "kind": kind, "config": json.dumps(config, sort_keys=True),
               "model": model, **extra}
    return atomic_write(path, lambda tmp: torch.save(payload, tmp))


def load_checkpoint(path: str | Path, kind: str | None = None) -> dict:
    """Read a checkpoint written by ``save_checkpoint``; ``config`` comes back parsed.

    Raises CheckpointError when the file is unsafe, not of this format, or of another ``kind``.
    """
    data = load_weights_only(path)
    if not isinstance(data, dict) or data.get("format") != CHECKPOINT_FORMAT:
        found = data.get("format") if isinstance(data, dict) else type(data).__name__
        raise CheckpointError(ERR_NOT_CHECKPOINT.format(path=path, reason=f"expected format {CHECKPOINT_FORMAT!r}, "
                                                                          f"got {found!r}"))
    if kind is not None and data.get("kind") != kind:
        raise CheckpointError(ERR_NOT_CHECKPOINT.format(path=path, reason=f"expected a {kind} checkpoint, "
                                                                          f"got {data.get('kind')!r}"))
    try:
        data["config"] = json.loads(data["config"])
    except (KeyError, TypeError, json.JSONDecodeError):
        raise CheckpointError(ERR_NOT_CHECKPOINT.format(path=path, reason="config is not JSON")) from None
    return data


def model_from_checkpoint(ckpt: dict, path, config_cls, model_cls, what: str, record_defaults: dict | None = None):
    """The network of a loaded checkpoint: ``config_cls(**ckpt["config"]["task"]["net"])`` (JSON lists back to
    tuples), its weights loaded as float32 (float16 files included). Raises CheckpointError naming ``what``.

    record_defaults: values of options the stored config lacks (options added after the file was written,
    with the value the file was made with), e.g. ``uvmodel.nets.rgb2uv.RECORD_DEFAULTS``."""
    try:
        net = {**(record_defaults or {}), **ckpt["config"]["task"]["net"]}
        net = {k: tuple(v) if isinstance(v, list) else v for k, v in net.items()}
        model = model_cls(config_cls(**net))
        model.load_state_dict({k: v.float() if v.is_floating_point() else v for k, v in ckpt["model"].items()})
    except (KeyError, TypeError, ValueError, RuntimeError) as exc:
        raise CheckpointError(f"{path}: not a usable {what} checkpoint ({str(exc).splitlines()[0]})") from None
    return model
