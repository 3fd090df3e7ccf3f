"""Reading savo checkpoints: :func:`load_checkpoint` (the raw dict) and :func:`load_model`
(the generator, for inference).

The format (``savo-checkpoint/1``, loaded with ``torch.load(..., weights_only=True)``) and
how training writes and rotates checkpoints are in :mod:`savo.train.checkpoint`, which
re-exports everything here. This module sits below ``train`` and ``infer`` so that inference
reads checkpoints without depending on the training package.
"""

from __future__ import annotations

import errno
import pickle
from pathlib import Path
from typing import Any

import torch

from savo.config import Config, config_from_dict
from savo.errors import SavoError
from savo.models.sequence_model import SequenceModel
from savo.version import __version__

__all__ = ["FORMAT", "load_checkpoint", "checkpoint_config", "load_model", "state_mismatch", "unwrap"]

FORMAT = "savo-checkpoint/1"


def unwrap(module: torch.nn.Module) -> torch.nn.Module:
    """The module inside a DistributedDataParallel (or torch.compile) wrapper."""
    while hasattr(module, "module") and isinstance(module.module, torch.nn.Module):
        module = module.module
    return getattr(module, "_orig_mod", module)


def load_checkpoint(path: str | Path, map_location: Any = "cpu") -> dict[str, Any]:
    """Read a checkpoint with ``weights_only=True``.

    Raises :class:`SavoError` naming the file when it is missing, unreadable, corrupt
    (e.g. truncated) or not a ``savo-checkpoint/1`` file.
    """
    path = Path(path)
    if not path.is_file():
        raise SavoError(f"{path}: no such checkpoint file")
    try:
        size = path.stat().st_size
    except OSError as e:
        raise SavoError(f"{path}: cannot read checkpoint ({e.strerror or e})") from None
    if size == 0:
        raise SavoError(f"{path}: corrupt checkpoint: the file is empty (0 bytes; an interrupted copy or write?)")
    try:
        ckpt = torch.load(path, map_location=map_location, weights_only=True)
    except OSError as e:
        if e.errno in (errno.EACCES, errno.EPERM, errno.EIO, errno.EISDIR, errno.ENOENT):
            raise SavoError(f"{path}: cannot read checkpoint ({e.strerror or e})") from None
        # torch's zip reader reports a cut-off archive as an OSError (EINVAL) of its own
        raise SavoError(f"{path}: {_load_failure(e, size)}") from None
    except Exception as e:  # a truncated/garbled file fails inside the unpickler or zip reader
        raise SavoError(f"{path}: {_load_failure(e, size)}") from None
    if not isinstance(ckpt, dict) or ckpt.get("format") != FORMAT:
        found = ckpt.get("format") if isinstance(ckpt, dict) else type(ckpt).__name__
        newer = _format_version(found)
        if newer is not None and newer > _format_version(FORMAT):
            written_by = ckpt.get("savo_version") if isinstance(ckpt, dict) else None
            raise SavoError(
                f"{path}: written by a newer savo{f' ({written_by})' if written_by else ''} in format {found!r}; "
                f"savo {__version__} reads {FORMAT!r}: upgrade savo to load it"
            )
        raise SavoError(f"{path}: not a savo checkpoint (expected format {FORMAT!r}, found {found!r})")
    for key in ("step", "config", "model"):
        if key not in ckpt:
            raise SavoError(f"{path}: savo checkpoint lacks its {key!r} entry")
    if not isinstance(ckpt["model"], dict) or not isinstance(ckpt["config"], dict):
        raise SavoError(f"{path}: savo checkpoint whose 'model' or 'config' entry is not a mapping")
    return ckpt


def _format_version(fmt: Any) -> int | None:
    """3 for ``"savo-checkpoint/3"``; None for anything else."""
    if isinstance(fmt, str) and fmt.startswith("savo-checkpoint/"):
        tail = fmt.rsplit("/", 1)[1]
        if tail.isdigit():
            return int(tail)
    return None


def _load_failure(e: Exception, size: int) -> str:
    """What is wrong with a file ``torch.load(weights_only=True)`` refused, in one line."""
    text = " ".join(str(e).split())
    if isinstance(e, pickle.UnpicklingError) and "Unsupported global:" in text:
        # The safe loader met a pickled Python object (code): never run it.
        detail = text.split("Unsupported global:", 1)[1].split(". ")[0].strip()
        return (
            "refused: the checkpoint holds pickled Python objects (code), which the safe loader "
            f"(weights_only=True) never runs ({detail[:120]}); savo checkpoints hold only tensors and plain data"
        )
    if "WeightsUnpickler error:" in text:  # bytes that are no pickle at all: torch's advice does not apply
        first = text.split("WeightsUnpickler error:", 1)[1].split(" Check the documentation")[0].strip()
    else:
        first = text.split(". ")[0] if text else type(e).__name__
    return f"corrupt or truncated checkpoint ({size} bytes; {first[:160]})"


def state_mismatch(model: torch.nn.Module, state: dict[str, Any], limit: int = 3) -> str:
    """Which entries of ``state`` do not fit ``model`` (missing, unexpected, another shape), in one line."""
    own = unwrap(model).state_dict()
    missing = [k for k in own if k not in state]
    unexpected = [k for k in state if k not in own]
    shaped = [
        f"{k} {tuple(getattr(state[k], 'shape', ()))} vs {tuple(own[k].shape)}"
        for k in own
        if k in state and getattr(state[k], "shape", None) != own[k].shape
    ]
    parts = []
    for name, keys in (("missing", missing), ("unexpected", unexpected), ("of another shape (file vs model)", shaped)):
        if keys:
            more = f", ... (+{len(keys) - limit})" if len(keys) > limit else ""
            parts.append(f"{len(keys)} {name}: {', '.join(keys[:limit])}{more}")
    return "; ".join(parts) if parts else "all tensors fit"


def checkpoint_config(ckpt: dict[str, Any], path: str | Path = "checkpoint") -> Config:
    """The resolved Config stored in a checkpoint. The options removed since it was written
    (:data:`savo.config.RETIRED_OPTIONS`) are dropped where they are off; one that is on is a
    ConfigError naming it."""
    return config_from_dict(ckpt["config"], where=f"{path} (stored config)")


def load_model(path: str | Path, device: str | torch.device = "cpu") -> tuple[torch.nn.Module, Config]:
    """The trained generator of a checkpoint, ready for inference.

    Returns ``(model, cfg)``: ``model`` is the :class:`savo.models.sequence_model.SequenceModel`
    built from the checkpoint's own config, with the checkpoint's weights (strict), in
    ``eval()`` mode, on ``device``; no discriminator is built (inference never needs it).
    ``cfg`` is the resolved training config (image size ``cfg.data.height/width``,
    ``cfg.model`` switches). Raises :class:`SavoError` for a missing/corrupt file or a
    checkpoint whose weights do not fit the model its config describes.
    """
    ckpt = load_checkpoint(path, map_location="cpu")
    cfg = checkpoint_config(ckpt, path)
    model = SequenceModel.from_config(cfg)
    model.discriminator = None  # training only; its weights stay in ckpt["discriminator"]
    weights = ckpt["model"]
    try:
        model.load_state_dict(weights, strict=True)
    except RuntimeError:
        raise SavoError(
            f"{path}: weights do not match the model its config describes (another architecture, or a "
            f"savo version with other networks): {state_mismatch(model, weights)}"
        ) from None
    return model.to(device).eval(), cfg
