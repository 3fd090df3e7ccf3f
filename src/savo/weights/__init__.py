"""Weights shipped with savo: the default checkpoint of ``savo infer`` and ``savo adapt``.

``savo_synthetic_cpu.pt`` is a ``savo-checkpoint/1`` file (it loads with
``torch.load(weights_only=True)``, like every savo checkpoint) of the CPU-preset model
trained on the built-in synthetic world. It is package data (``weights/*.pt``); a build
without it still works with ``--checkpoint``.
"""

from __future__ import annotations

from pathlib import Path

from savo.errors import DataError

__all__ = ["DEFAULT_WEIGHTS", "default_checkpoint"]

#: File name of the default checkpoint inside this package.
DEFAULT_WEIGHTS = "savo_synthetic_cpu.pt"


def default_checkpoint() -> Path:
    """Path of the shipped default checkpoint; DataError when this installation lacks it."""
    path = Path(__file__).resolve().parent / DEFAULT_WEIGHTS
    if not path.is_file():
        raise DataError(
            path,
            "the default weights are not installed (this savo build ships without them); "
            "pass --checkpoint CKPT (a checkpoint of savo train)",
        )
    return path
