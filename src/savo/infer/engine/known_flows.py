"""Pair flows computed once and used twice: the self-calibration's warm-up
(:class:`~savo.infer.engine.self_calibration.SelfCalibrationStage`) reads a file's first
frames and computes the DIS flows the geometric stage computes again for the same pairs when
the run starts from the first frame (the same grey frames at the same geometry resolution,
the same DIS preset; the warm-up's start from zero, the stage's own from the last pair's,
:func:`~savo.infer.engine.geometric_pose.pair_flows`, so they differ by where DIS started,
not by what it measures: the stage takes them as they are and starts its next pair from the
last of them). The warm-up :meth:`KnownFlows.put` them here and the geometric stage
(:meth:`~savo.infer.engine.geometric_pose.GeometricPose.observe`) :meth:`KnownFlows.take` s
them instead of computing them.

A pair is found by the bytes of its two frames (a 128-bit BLAKE2 digest of each), not by a
frame number: a run that starts elsewhere (``--resume``), skips a frame or reads other pixels
misses and computes its own flows, never takes another pair's. Memory is bounded by
``max_bytes``; the first miss empties the store (the run has passed the warm-up's frames or
never matched them), so nothing is held for the rest of a run.
"""

from __future__ import annotations

import hashlib
import threading

import numpy as np

__all__ = ["KnownFlows"]


def _digest(image: np.ndarray) -> bytes:
    a = np.ascontiguousarray(image)
    return hashlib.blake2b(a.data, digest_size=16, person=repr(a.shape).encode()[:16]).digest()


class KnownFlows:
    """Flows of frame pairs, found by the pair's pixels.

    Args:
        max_bytes: the flows kept at most; pairs offered beyond it are not kept (the run
            needs the first ones first).
    """

    def __init__(self, max_bytes: int = 256 * 2**20):
        if max_bytes < 0:
            raise ValueError(f"max_bytes must be >= 0, got {max_bytes}")
        self.max_bytes = int(max_bytes)
        self._pairs: dict[tuple[bytes, bytes], tuple[np.ndarray, np.ndarray]] = {}
        self._lock = threading.Lock()  # the warm-up and the engine's worker may be different threads
        self.nbytes = 0
        self.taken = 0
        self.closed = False

    def __len__(self) -> int:
        return len(self._pairs)

    def put(self, prev: np.ndarray, new: np.ndarray, flows: tuple[np.ndarray, np.ndarray]) -> bool:
        """Keep the (forward ``F(prev, new)``, backward ``F(new, prev)``) flows of the pair of
        (H, W) grey frames; False where the store is full or closed (they are not kept)."""
        size = sum(int(f.nbytes) for f in flows)
        with self._lock:
            if self.closed or self.nbytes + size > self.max_bytes:
                return False
            self._pairs[(_digest(prev), _digest(new))] = flows
            self.nbytes += size
            return True

    def take(self, prev: np.ndarray, new: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
        """The pair's flows, removed from the store; None where it holds none (and then the
        store is emptied and closed: a run that misses once has left the frames it holds)."""
        with self._lock:
            if not self._pairs:
                return None
            flows = self._pairs.pop((_digest(prev), _digest(new)), None)
            if flows is None:
                self._clear()
                return None
            self.nbytes -= sum(int(f.nbytes) for f in flows)
            self.taken += 1
            return flows

    def _clear(self) -> None:
        self._pairs.clear()
        self.nbytes = 0
        self.closed = True
