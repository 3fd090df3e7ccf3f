"""The warm-up frames of a live stream that calibrates itself, kept to be solved again.

A live source (``savo.Odometry`` with no ``K``, a camera) cannot be read twice, so its first
frames take the network's pose while the self-calibration collects their flows
(:mod:`savo.infer.engine.self_calibration`). :class:`WarmUpFrames` keeps the last of them
(the native grey frame, the network's depth and pose, the online step) and holds their
refined steps back; when the estimate settles, :meth:`WarmUpFrames.resolve` runs the new
geometric stage over them in order, and their geometric steps become the refined
trajectory's (``trajectory_refined_kitti.txt``, :attr:`Odometry.refined_trajectory`). The
online trajectory keeps the network's steps (what was handed out stays), and the stream's
geometric stage goes on from the last warm-up frame, so the first frame after the warm-up
is a geometric step as well.

Bounds: at most ``max_frames`` frames (96: the warm-up settles at its first or second check,
48 or 96 frames, on a video that turns) and ``max_bytes`` of grey frames (256 MiB: 96 frames
of 1080p take 200 MiB); older frames keep their online step in the refined trajectory too.
Solving them runs on the caller's thread in the frame where the estimate settles (about
30 ms a frame of 1226x370 on a 2-core CPU, 50 with ``camera_height``: a pause of 1.5-5 s
once).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from typing import Callable

import numpy as np

__all__ = ["WarmUpFrames", "WarmUpFrame"]


@dataclass
class WarmUpFrame:
    index: int  # the frame's index in the stream
    grey: np.ndarray  # (h0, w0) uint8 native grey frame (undistorted where the lens is known)
    depth: np.ndarray  # (h, w) float32 network depth
    T: np.ndarray | None  # (4, 4) the network's T_{t-1}_t, None for the stream's first frame
    online: np.ndarray | None  # (4, 4) the step handed out online, None for the first frame


class WarmUpFrames:
    """The last warm-up frames of a stream and their held-back refined steps.

    Args:
        max_frames: frames kept at most.
        max_bytes: bytes of grey frames kept at most.
    """

    def __init__(self, max_frames: int = 96, max_bytes: int = 256 << 20):
        if max_frames < 2:
            raise ValueError(f"max_frames must be at least 2, got {max_frames}")
        self.max_frames = int(max_frames)
        self.max_bytes = int(max_bytes)
        self._frames: deque[WarmUpFrame] = deque()
        self._bytes = 0

    def __len__(self) -> int:
        return len(self._frames)

    def add(self, frame: WarmUpFrame) -> list[tuple[int, np.ndarray]]:
        """Keep ``frame``; returns the (index, online step) of the frames that no longer fit,
        oldest first, to be handed out as they are (the refined trajectory is in order)."""
        self._frames.append(frame)
        self._bytes += frame.grey.nbytes
        dropped = []
        while len(self._frames) > self.max_frames or (self._bytes > self.max_bytes and len(self._frames) > 1):
            old = self._frames.popleft()
            self._bytes -= old.grey.nbytes
            if old.online is not None:
                dropped.append((old.index, old.online))
        return dropped

    def online(self) -> list[tuple[int, np.ndarray]]:
        """The held-back frames' online steps (the stream ended before the estimate settled)."""
        out = [(f.index, f.online) for f in self._frames if f.online is not None]
        self._frames.clear()
        self._bytes = 0
        return out

    def resolve(self, solve: Callable[[WarmUpFrame], np.ndarray | None]) -> tuple[list[tuple[int, np.ndarray]], int]:
        """Every kept frame through ``solve`` in order (the new geometric stage: it observes
        each frame and returns its step, None where it has no previous frame); returns
        ((index, step) of every held-back frame: the solved step, or the online one where
        ``solve`` gave none; how many were solved)."""
        out, solved = [], 0
        for f in self._frames:
            step = solve(f)
            if f.online is None:
                continue
            if step is not None and np.all(np.isfinite(step)):
                out.append((f.index, step))
                solved += 1
            else:
                out.append((f.index, f.online))
        self._frames.clear()
        self._bytes = 0
        return out, solved
