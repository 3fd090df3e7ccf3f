"""Dense optical flow of consecutive frames (the input of the paper's FlowEncoder, Sec. 3.1).

The paper computes a classic optical flow (its ref. [classicopticalflow]); savo computes
it with OpenCV on grey images at network resolution, by one of two methods
(``data.flow_method``, :func:`flow_params_for`):

- ``farneback`` (:data:`FARNEBACK`, the paper preset's): ``pyr_scale 0.5, levels 3,
  winsize 15, iterations 3, poly_n 5, poly_sigma 1.2, flags 0``, OpenCV's documented
  typical values. OpenCV stops the pyramid where a level would be under 32 px, so at
  64x192 only two levels are used, and motions beyond a few pixels are underestimated:
  on the synthetic world's test frames (GT flow from GT depth and motion) its end-point
  error is 2.45 px mean, and 5.6 px on the 36 % of pixels that move more than 5 px
  (9.3 px on average).
- ``dis`` (:data:`DIS`, the CPU preset's): OpenCV's Dense Inverse Search flow (Kroeger
  et al. 2016) with its ``MEDIUM`` preset. On the same frames: 1.04 px mean, 2.2 px on the
  fast-moving pixels, and faster (1.8 ms a 64x192 pair against 2.7 ms on one core).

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
from typing import ClassVar, Union

import numpy as np

__all__ = [
    "FarnebackParams",
    "FARNEBACK",
    "DISParams",
    "DIS",
    "FlowParams",
    "flow_params_for",
    "dense_flow",
    "farneback_flow",
    "dis_flow",
    "normalise_flow",
    "to_grey",
]


@dataclass(frozen=True)
class FarnebackParams:
    """Arguments of ``cv2.calcOpticalFlowFarneback`` (part of the flow-cache key)."""

    method: ClassVar[str] = "farneback"
    pyr_scale: float = 0.5
    levels: int = 3
    winsize: int = 15
    iterations: int = 3
    poly_n: int = 5
    poly_sigma: float = 1.2
    flags: int = 0

    def as_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class DISParams:
    """Settings of ``cv2.DISOpticalFlow`` (part of the flow-cache key)."""

    method: ClassVar[str] = "dis"
    preset: str = "medium"  # ultrafast | fast | medium: OpenCV's DISOPTICAL_FLOW_PRESET_*

    def as_dict(self) -> dict:
        return asdict(self)


FlowParams = Union[FarnebackParams, DISParams]

#: The Farneback parameters savo uses everywhere (training, ``savo prepare``, inference).
FARNEBACK = FarnebackParams()
#: The DIS settings of ``data.flow_method=dis``.
DIS = DISParams()


def flow_params_for(method: str) -> FlowParams:
    """The fixed parameters of a ``data.flow_method`` (``farneback`` or ``dis``)."""
    if method == "farneback":
        return FARNEBACK
    if method == "dis":
        return DIS
    raise ValueError(f"unknown flow method {method!r} (known: farneback, dis)")


def dense_flow(prev_grey: np.ndarray, next_grey: np.ndarray, params: FlowParams = FARNEBACK) -> np.ndarray:
    """``F(prev, next)`` by the method of ``params`` (see :func:`farneback_flow`, :func:`dis_flow`)."""
    if isinstance(params, DISParams):
        return dis_flow(prev_grey, next_grey, params)
    return farneback_flow(prev_grey, next_grey, params)


def _check_pair(fn: str, prev_grey: np.ndarray, next_grey: np.ndarray) -> None:
    for name, img in (("prev_grey", prev_grey), ("next_grey", next_grey)):
        if not isinstance(img, np.ndarray) or img.ndim != 2 or img.dtype != np.uint8:
            got = (img.shape, img.dtype) if isinstance(img, np.ndarray) else type(img).__name__
            raise ValueError(f"{fn}: {name} must be an (H, W) uint8 array, got {got}")
    if prev_grey.shape != next_grey.shape:
        raise ValueError(f"{fn}: image sizes differ: {prev_grey.shape} vs {next_grey.shape}")


_DIS_PRESETS = {"ultrafast": "DISOPTICAL_FLOW_PRESET_ULTRAFAST", "fast": "DISOPTICAL_FLOW_PRESET_FAST", "medium": "DISOPTICAL_FLOW_PRESET_MEDIUM"}


def dis_flow(prev_grey: np.ndarray, next_grey: np.ndarray, params: DISParams = DIS) -> np.ndarray:
    """OpenCV's DIS flow ``F(prev, next)``, same inputs and output as :func:`farneback_flow`."""
    import cv2

    _check_pair("dis_flow", prev_grey, next_grey)
    if params.preset not in _DIS_PRESETS:
        raise ValueError(f"dis_flow: unknown preset {params.preset!r} (known: {', '.join(_DIS_PRESETS)})")
    # A new instance per call: cheap (microseconds), and no state shared between threads.
    dis = cv2.DISOpticalFlow_create(getattr(cv2, _DIS_PRESETS[params.preset]))
    return dis.calc(prev_grey, next_grey, None).astype(np.float32, copy=False)


def farneback_flow(prev_grey: np.ndarray, next_grey: np.ndarray, params: FarnebackParams = FARNEBACK) -> np.ndarray:
    """Farneback flow ``F(prev, next)``.

    Args:
        prev_grey, next_grey: (H, W) uint8 grey images of the same size.
        params: Farneback parameters (default :data:`FARNEBACK`).
    Returns:
        (H, W, 2) float32 flow in pixels on the grid of ``prev_grey`` (channel 0 = u, 1 = v).
    """
    import cv2

    _check_pair("farneback_flow", prev_grey, next_grey)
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
