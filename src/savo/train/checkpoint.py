"""Checkpoint format, atomic saving, rotation and loading (training and inference).

A checkpoint is one ``torch.save`` file that loads with
``torch.load(path, map_location=..., weights_only=True)``: it holds only tensors, dicts,
lists, numbers, strings and None. Format ``savo-checkpoint/1``::

    {
      "format": "savo-checkpoint/1",
      "savo_version": "0.1.0",
      "step": int,                      # training iterations completed
      "config": dict,                   # the resolved Config (Config.to_dict())
      "model": state_dict,              # the generator: SequenceModel without discriminator
      "discriminator": state_dict | None,
      "optimizers": {"generator": state_dict, "discriminator": state_dict | None},
      "schedulers": {"generator": state_dict, "discriminator": state_dict | None},
      "scalers": {"generator": state_dict, "discriminator": state_dict} | None,  # fp16 only
      "rng": dict,                      # savo.train.rng.capture_rng_state() of rank 0
      "rng_ranks": list[dict] | None,   # every rank's RNG state for multi-process runs
      "data_state": dict,               # sampler position (epoch, batch_in_epoch, ...)
      "best_val": float | None,         # best validation score so far (lower is better)
      "best_metric": str | None,        # which validation value best_val is
      "world_size": int,
      "nonfinite_in_row": int,
    }

A run folder holds ``checkpoints/step_0001000.pt`` (the last ``train.keep_last`` are kept),
``checkpoints/last.pt`` (the newest) and ``checkpoints/best.pt`` (best validation), and
the resolved ``config.yaml`` beside them. For inference use :func:`load_model`. Reading
(:func:`load_checkpoint`, :func:`load_model`, :func:`checkpoint_config`) is in
:mod:`savo.checkpoint_io` and re-exported here.
"""

from __future__ import annotations

import contextlib
import os
import re
import shutil
import tempfile
from pathlib import Path
from typing import Any

import torch

# Reading checkpoints lives below train/ (inference needs it without training); re-exported here.
from savo.checkpoint_io import (  # noqa: F401
    FORMAT,
    checkpoint_config,
    load_checkpoint,
    load_model,
    state_mismatch,
    unwrap,
)
from savo.config import Config
from savo.errors import DataError, SavoError
from savo.utils.atomic import atomic_torch_save, remove_stale_temporaries
from savo.version import __version__

STEP_FILE = re.compile(r"^step_(\d{7,})\.pt$")


def step_filename(step: int) -> str:
    return f"step_{step:07d}.pt"


def generator_state_dict(model: torch.nn.Module) -> dict[str, torch.Tensor]:
    """The model's state without its discriminator (stored separately)."""
    return {k: v for k, v in unwrap(model).state_dict().items() if not k.startswith("discriminator.")}


def _sd(obj: Any) -> Any:
    return None if obj is None else obj.state_dict()


def make_checkpoint(
    *,
    step: int,
    config: Config,
    model: torch.nn.Module,
    discriminator: torch.nn.Module | None = None,
    optimizers: dict[str, Any] | None = None,
    schedulers: dict[str, Any] | None = None,
    scalers: dict[str, Any] | None = None,
    rng: dict | None = None,
    rng_ranks: list[dict] | None = None,
    data_state: dict | None = None,
    best_val: float | None = None,
    best_metric: str | None = None,
    world_size: int = 1,
    nonfinite_in_row: int = 0,
) -> dict[str, Any]:
    """Assemble the checkpoint dict (see the module docstring) from live objects.

    ``optimizers``/``schedulers``/``scalers`` map ``"generator"``/``"discriminator"`` to
    objects with ``state_dict()`` (or None).
    """
    return {
        "format": FORMAT,
        "savo_version": __version__,
        "step": int(step),
        "config": config.to_dict(),
        "model": generator_state_dict(model),
        "discriminator": None if discriminator is None else unwrap(discriminator).state_dict(),
        "optimizers": {k: _sd(v) for k, v in (optimizers or {}).items()},
        "schedulers": {k: _sd(v) for k, v in (schedulers or {}).items()},
        "scalers": None if not scalers else {k: _sd(v) for k, v in scalers.items()},
        "rng": rng,
        "rng_ranks": rng_ranks,
        "data_state": data_state,
        "best_val": None if best_val is None else float(best_val),
        "best_metric": best_metric,
        "world_size": int(world_size),
        "nonfinite_in_row": int(nonfinite_in_row),
    }


def save_checkpoint(path: str | Path, checkpoint: dict[str, Any]) -> Path:
    """Write ``checkpoint`` (from :func:`make_checkpoint`) atomically to ``path``."""
    if checkpoint.get("format") != FORMAT:
        raise ValueError(f"not a {FORMAT} checkpoint dict")
    path = Path(path)
    atomic_torch_save(checkpoint, path)
    return path


def export_weights(src: str | Path, dst: str | Path) -> Path:
    """Write the weights-only version of checkpoint ``src`` to ``dst`` (atomically): format,
    version, step, config, generator and discriminator weights; no optimiser, schedule, RNG
    or data state (so it can start ``--init`` or ``savo adapt`` but not ``--resume``).
    This is how the shipped default weights (:mod:`savo.weights`) are made."""
    ckpt = load_checkpoint(src)
    slim = {k: ckpt.get(k) for k in ("format", "savo_version", "step", "config", "model", "discriminator")}
    slim.update(optimizers={}, schedulers={}, scalers={}, best_val=None, best_metric=None)
    return save_checkpoint(dst, slim)


def load_weights(model: torch.nn.Module, state: dict[str, torch.Tensor]) -> dict[str, list[str]]:
    """Load ``state`` into ``model`` non-strictly (``--init``); tensors of another shape are
    skipped too. Returns ``{"missing": [...], "unexpected": [...], "mismatched": [...]}``."""
    target = unwrap(model)
    own = target.state_dict()
    mismatched = sorted(k for k, v in state.items() if k in own and own[k].shape != v.shape)
    usable = {k: v for k, v in state.items() if k not in mismatched}
    result = target.load_state_dict(usable, strict=False)
    return {
        "missing": sorted(k for k in result.missing_keys if not k.startswith("discriminator.")),
        "unexpected": sorted(result.unexpected_keys),
        "mismatched": mismatched,
    }


def summarize_keys(report: dict[str, list[str]], limit: int = 8) -> str:
    """One or a few lines describing a :func:`load_weights` report."""
    parts = []
    for name in ("missing", "unexpected", "mismatched"):
        keys = report[name]
        if keys:
            shown = ", ".join(keys[:limit]) + (f", ... (+{len(keys) - limit})" if len(keys) > limit else "")
            parts.append(f"{len(keys)} {name}: {shown}")
    return "; ".join(parts) if parts else "all weights matched"


class CheckpointDir:
    """The ``checkpoints/`` folder of a run: rotation of ``step_*.pt``, ``last.pt``, ``best.pt``."""

    def __init__(self, root: str | Path, keep_last: int = 3):
        self.root = Path(root)
        self.keep_last = max(1, int(keep_last))

    @property
    def last(self) -> Path:
        return self.root / "last.pt"

    @property
    def best(self) -> Path:
        return self.root / "best.pt"

    def step_files(self) -> list[tuple[int, Path]]:
        if not self.root.is_dir():
            return []
        found = [(int(m.group(1)), p) for p in self.root.iterdir() if (m := STEP_FILE.match(p.name))]
        return sorted(found)

    def has_any(self) -> bool:
        return self.last.is_file() or bool(self.step_files())

    def latest(self) -> Path | None:
        """The newest checkpoint: ``last.pt``, else the highest ``step_*.pt``."""
        if self.last.is_file():
            return self.last
        files = self.step_files()
        return files[-1][1] if files else None

    def intact_latest(self) -> tuple[dict[str, Any], Path, list[tuple[Path, str]]] | None:
        """The newest checkpoint that loads: ``(checkpoint, path, damaged)`` where ``damaged``
        lists ``(path, problem)`` of the newer files that do not load (``last.pt`` first,
        then ``step_*.pt`` newest first); None when there is no checkpoint at all. Raises
        SavoError when there are checkpoints but none of them loads."""
        candidates = ([self.last] if self.last.is_file() else []) + [p for _, p in reversed(self.step_files())]
        if not candidates:
            return None
        damaged: list[tuple[Path, str]] = []
        for p in candidates:
            twin = next((q for q, _ in damaged if _same_file(p, q)), None)
            if twin is not None:  # last.pt is a hard link to the newest step file: the same bytes
                damaged.append((p, f"{p}: the same file as {twin.name}, which does not load"))
                continue
            try:
                return load_checkpoint(p), p, damaged
            except SavoError as e:
                damaged.append((p, str(e)))
        shown = "; ".join(problem for _, problem in damaged[:3])
        raise SavoError(f"{self.root}: no checkpoint of this run loads ({shown}); start a fresh run with another --out")

    def set_aside(self, path: Path) -> Path:
        """Rename a damaged checkpoint to ``NAME.damaged`` (kept, but out of rotation and resume)."""
        target = path.with_name(path.name + ".damaged")
        os.replace(path, target)
        return target

    def remove_temporaries(self) -> list[Path]:
        """Hidden temporaries of checkpoint writes a killed run left (rank 0 alone writes here)."""
        return remove_stale_temporaries(self.root, ("step_*", "last.pt", "best.pt"))

    def save(self, checkpoint: dict[str, Any]) -> Path:
        """Save as ``step_XXXXXXX.pt``, point ``last.pt`` at it, drop the oldest beyond keep_last."""
        step_path = save_checkpoint(self.root / step_filename(checkpoint["step"]), checkpoint)
        _replace_with_link(step_path, self.last)
        for _, old in self.step_files()[: -self.keep_last]:
            old.unlink(missing_ok=True)
        return step_path

    def save_best(self, checkpoint: dict[str, Any]) -> Path:
        return save_checkpoint(self.best, checkpoint)


def _replace_with_link(src: Path, dst: Path) -> None:
    """Make ``dst`` the same file as ``src`` atomically (a hard link; a copy where links fail)."""
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{dst.name}.", suffix=".tmp", dir=dst.parent)
        os.close(fd)
        os.unlink(tmp)
    except OSError as e:
        raise DataError(dst, f"cannot write ({e.strerror or e}); the previous file is unchanged") from None
    try:
        try:
            os.link(src, tmp)
        except OSError:
            shutil.copyfile(src, tmp)
        os.replace(tmp, dst)
    except OSError as e:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise DataError(dst, f"cannot write ({e.strerror or e}); the previous file is unchanged") from None


def _same_file(a: Path, b: Path) -> bool:
    try:
        return os.path.samefile(a, b)
    except OSError:
        return False
