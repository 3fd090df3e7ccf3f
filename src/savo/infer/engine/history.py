"""What the engine keeps of a stream: the trajectory, the steps, their sources and timings.

With ``keep`` N only the last N frames' poses, steps, sources and timings are kept (memory
stays flat over an endless stream); the frame count and the source counts cover every step.
"""

from __future__ import annotations

from collections import Counter, deque

import numpy as np

from savo.infer.engine.frame import STAGES

__all__ = ["StreamHistory"]


class StreamHistory:
    """The per-frame record of one stream since the last reset (``keep``: None, or the last N frames)."""

    def __init__(self, keep: int | None = None):
        self.frames = 0
        self.poses: deque[np.ndarray] = deque(maxlen=keep)
        self.relative: deque[np.ndarray] = deque(maxlen=keep)
        self.network_poses: deque[np.ndarray] = deque(maxlen=keep)
        self.sources: deque[str] = deque(maxlen=keep)
        self.source_counts: Counter[str] = Counter()  # pose sources of every step since reset
        self.length_counts: Counter[str] = Counter()  # length sources of every step since reset
        self.timings: dict[str, deque[float]] = {s: deque(maxlen=keep) for s in STAGES}

    def add(self, pose: np.ndarray, network_pose: np.ndarray, relative: np.ndarray | None, source: str,
            length_source: str, ms: dict[str, float]) -> None:
        """One frame done: its camera-to-world poses (the engine's and the network's own
        chain), its step ``relative`` (None for the first frame) and where it came from."""
        self.poses.append(pose)
        self.network_poses.append(network_pose)
        self.sources.append(source)
        self.frames += 1
        if relative is not None:
            self.relative.append(relative)
            self.source_counts[source] += 1
            self.length_counts[length_source] += 1
        for k in STAGES:
            self.timings[k].append(ms[k])

    @staticmethod
    def _stack(kept: deque) -> np.ndarray:
        return np.stack(list(kept)) if kept else np.zeros((0, 4, 4))

    @property
    def trajectory(self) -> np.ndarray:
        return self._stack(self.poses)

    @property
    def network_trajectory(self) -> np.ndarray:
        return self._stack(self.network_poses)

    @property
    def relative_poses(self) -> np.ndarray:
        return self._stack(self.relative)

    def median_timings(self, skip_first: int = 1) -> dict[str, float]:
        """Median ms per frame of each stage, leaving out the first ``skip_first`` frames (warm-up)."""
        out = {}
        for stage, kept in self.timings.items():
            values = list(kept)
            v = values[skip_first:] if len(values) > skip_first else values
            out[stage] = float(np.median(v)) if v else 0.0
        return out
