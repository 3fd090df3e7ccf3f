"""The progress bar of the engine's long loops (``savo infer``, evaluation), on stderr."""

from __future__ import annotations

import sys
from typing import Iterable

__all__ = ["progress_bar"]


def progress_bar(iterable: Iterable | None, total: int | None, desc: str, enabled: bool):
    """A tqdm bar over ``iterable`` (``unit`` frame), silent unless ``enabled``."""
    from tqdm import tqdm

    return tqdm(iterable, total=total, desc=desc, unit="frame", disable=not enabled, file=sys.stderr, dynamic_ncols=True)
