"""Frames ``savo infer`` skips before they reach the engine: blank ones and frozen repeats.

- **blank**: a frame whose grey values hardly vary (standard deviation under
  :data:`BLANK_STD` grey levels): black, white or a "no signal" screen. No depth or motion
  can be read from it.
- **duplicate**: a frame that repeats the last frame processed (mean absolute difference
  under :data:`DUPLICATE_MAD` grey levels on a subsampled grid): a frozen camera or a
  stalled decoder repeating its buffer. Skipping it keeps a frozen stretch from adding
  steps; the next moving frame is paired with the last one processed, and the TUM
  timestamps (source position / fps) keep the gap. A real camera at a standstill still
  differs by its sensor noise (about 1-3 levels), so it is not a duplicate.

Both are counted in ``summary.json`` (``skipped``) and logged once per stretch.
"""

from __future__ import annotations

import numpy as np

__all__ = ["FrameScreen", "BLANK_STD", "DUPLICATE_MAD"]

#: Grey-level standard deviation under which a frame is blank.
BLANK_STD = 1.0
#: Mean absolute difference (grey levels) under which a frame repeats the previous one.
DUPLICATE_MAD = 0.5
#: Subsampling stride of the checks (they cost well under a millisecond on KITTI frames).
STRIDE = 4


class FrameScreen:
    """Call :meth:`check` with each frame in order; it says why a frame should be skipped."""

    def __init__(self, skip_duplicates: bool = True, skip_blank: bool = True):
        self.skip_duplicates = skip_duplicates
        self.skip_blank = skip_blank
        self._last: np.ndarray | None = None

    def check(self, image: np.ndarray) -> tuple[str, str] | None:
        """``(reason, detail)`` for a frame to skip (``blank`` | ``duplicate``), None for a
        frame to process (which becomes the reference of the next duplicate check)."""
        sample = np.asarray(image)[::STRIDE, ::STRIDE].astype(np.float32)
        if self.skip_blank:
            std = float(sample.std())
            if std < BLANK_STD:
                return "blank", f"a blank frame (grey levels vary by {std:.2f}, mean {float(sample.mean()):.0f})"
        if self.skip_duplicates and self._last is not None and self._last.shape == sample.shape:
            mad = float(np.abs(sample - self._last).mean())
            if mad < DUPLICATE_MAD:
                return "duplicate", f"repeats the previous frame (mean difference {mad:.2f} grey levels: frozen?)"
        self._last = sample
        return None

    def prime(self, image: np.ndarray) -> None:
        """Make ``image`` the reference of the next duplicate check (the frame a resumed run
        starts from)."""
        self._last = np.asarray(image)[::STRIDE, ::STRIDE].astype(np.float32)
