"""Dense optical flow of consecutive frames (the input of the paper's FlowEncoder, Sec. 3.1).

The paper computes a classic optical flow (its ref. [classicopticalflow]); savo uses
OpenCV's Farneback flow on grey images at network resolution, with fixed parameters
(:data:`FARNEBACK`): ``pyr_scale 0.5, levels 3, winsize 15, iterations 3, poly_n 5,
poly_sigma 1.2, flags 0`` - OpenCV's documented typical values. At 128x416 the largest
KITTI motions (about 15 px near the image borders at 10 Hz) are within what three pyramid
levels with a 15 px window recover, so no tuning for that size was needed.

Flow convention: ``flow = F(prev, next)`` is defined on the grid of ``prev``:
``prev[y, x] ~ next[y + flow[y, x, 1], x + flow[y, x, 0]]``; channel 0 is the horizontal
(u) component, channel 1 the vertical (v) one, in pixels. Batches carry it divided by
(W, H) (:func:`normalise_flow`), so it does not depend on the image size.

Threads: savo leaves OpenCV's thread pool alone in DataLoader workers. Calling
``cv2.setNumThreads`` in a forked worker whose parent has already used OpenCV's pool
deadlocks (seen with OpenCV 5.1), and Farneback at 128x416 gains little from threads
(about 9 ms a pair on one thread). ``savo prepare`` runs its own worker processes with
the ``spawn`` start method and one OpenCV thread each.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

__all__ = [
    "FarnebackParams",
    "FARNEBACK",
    "farneback_flow",
    "normalise_flow",
    "to_grey",
]


@dataclass(frozen=True)
class FarnebackParams:
    """Arguments of ``cv2.calcOpticalFlowFarneback`` (part of the flow-cache key)."""

    pyr_scale: float = 0.5
    levels: int = 3
    winsize: int = 15
    iterations: int = 3
    poly_n: int = 5
    poly_sigma: float = 1.2
    flags: int = 0

    def as_dict(self) -> dict:
        return asdict(self)


#: The parameters savo uses everywhere (training, ``savo prepare``, inference).
FARNEBACK = FarnebackParams()


def farneback_flow(prev_grey: np.ndarray, next_grey: np.ndarray, params: FarnebackParams = FARNEBACK) -> np.ndarray:
    """Farneback flow ``F(prev, next)``.

    Args:
        prev_grey, next_grey: (H, W) uint8 grey images of the same size.
        params: Farneback parameters (default :data:`FARNEBACK`).
    Returns:
        (H, W, 2) float32 flow in pixels on the grid of ``prev_grey`` (channel 0 = u, 1 = v).
    """
    import cv2

    for name, img in (("prev_grey", prev_grey), ("next_grey", next_grey)):
        if not isinstance(img, np.ndarray) or img.ndim != 2 or img.dtype != np.uint8:
            got = (img.shape, img.dtype) if isinstance(img, np.ndarray) else type(img).__name__
            raise ValueError(f"farneback_flow: {name} must be an (H, W) uint8 array, got {got}")
    if prev_grey.shape != next_grey.shape:
        raise ValueError(f"farneback_flow: image sizes differ: {prev_grey.shape} vs {next_grey.shape}")
    flow = cv2.calcOpticalFlowFarneback(
        prev_grey,
        next_grey,
        None,
        params.pyr_scale,
        params.levels,
        params.winsize,
        params.iterations,
        params.poly_n,
        params.poly_sigma,
        params.flags,
    )
    return flow.astype(np.float32, copy=False)


def normalise_flow(flow: np.ndarray, width: int, height: int) -> np.ndarray:
    """(H, W, 2) flow in pixels -> the same divided by ``(width, height)`` (float32)."""
    flow = np.asarray(flow)
    if flow.ndim != 3 or flow.shape[2] != 2:
        raise ValueError(f"normalise_flow: flow must have shape (H, W, 2), got {flow.shape}")
    return (flow / np.array([width, height], dtype=np.float32)).astype(np.float32, copy=False)


def to_grey(rgb: np.ndarray) -> np.ndarray:
    """(H, W, 3) uint8 RGB -> (H, W) uint8 grey (ITU-R 601 weights, as OpenCV)."""
    import cv2

    return cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)
