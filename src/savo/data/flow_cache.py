"""On-disk cache of the optical flows of un-augmented frames (filled by ``savo prepare``).

A cached flow is only valid for the exact images it was computed from, so the cache is
used only where a dataset serves frames without augmentation (validation, evaluation,
``data.augment=false`` training); augmented training clips always compute their flow on
the augmented frames.

Layout: ``<data.flow_cache>/<key>/<sequence>/<prev>_<next>-<sig>.npy`` where

- ``key`` hashes everything that changes the flow of a frame pair: the dataset's identity
  (kind, resolved root, camera, ...), the network size ``H x W``, the flow method and its parameters,
  the storage format and a format version (``meta.json`` beside records them);
- ``sig`` hashes the size and modification time of the two source files, so a re-rendered
  or replaced image never reuses a stale flow.

Each file is (H, W, 2) float16 flow already divided by (W, H) (about 0.2 MB at 128x416);
float16 keeps it to ~1e-3 relative precision, below the flow's own error. Files are
written atomically, so concurrent DataLoader workers or ``prepare`` processes may fill
the same cache. ``savo prepare`` (:mod:`savo.data.prepare`) fills it ahead of training.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import re
from pathlib import Path

import numpy as np

from savo.data.flow import FlowParams
from savo.utils.atomic import atomic_open, atomic_write_json

__all__ = ["FlowCache", "source_signature"]

CACHE_VERSION = 1

log = logging.getLogger(__name__)


def _digest(obj) -> str:
    return hashlib.sha1(json.dumps(obj, sort_keys=True, default=str).encode()).hexdigest()


def source_signature(*paths: str | Path | None) -> str:
    """Short hash of the size and mtime of the given source files ('' parts for None/missing)."""
    parts = []
    for p in paths:
        if p is None:
            parts.append(None)
            continue
        try:
            st = os.stat(p)
            parts.append([st.st_size, st.st_mtime_ns])
        except OSError:
            parts.append(None)
    return _digest(parts)[:10]


class FlowCache:
    """Flows of frame pairs of one dataset at one network size and one flow setting."""

    def __init__(self, root: str | Path, identity: dict, height: int, width: int, params: FlowParams):
        self.meta = {
            "version": CACHE_VERSION,
            "dataset": identity,
            "height": int(height),
            "width": int(width),
            params.method: params.as_dict(),  # "farneback": as before DIS existed, so old caches stay valid
            "storage": "float16, divided by (W, H)",
        }
        self.key = _digest(self.meta)[:16]
        self.dir = Path(root).expanduser() / self.key
        self.height, self.width = int(height), int(width)
        self._meta_written = False

    def path(self, sequence: str, prev_id: int, next_id: int, signature: str) -> Path:
        safe = re.sub(r"[^A-Za-z0-9_.-]+", "_", sequence).strip("._") or "seq"
        return self.dir / safe / f"{int(prev_id):010d}_{int(next_id):010d}-{signature}.npy"

    def load(self, sequence: str, prev_id: int, next_id: int, signature: str) -> np.ndarray | None:
        """(H, W, 2) float32 normalised flow, or None on a miss.

        A damaged entry (truncated by a full disk, garbled, of another shape, non-finite) is
        also a miss, with a warning naming the file: the caller recomputes the flow and its
        :meth:`save` replaces the file."""
        p = self.path(sequence, prev_id, next_id, signature)
        try:
            flow = np.load(p, allow_pickle=False)
        except FileNotFoundError:
            return None
        except (OSError, ValueError, EOFError) as e:
            return self._damaged(p, f"unreadable: {' '.join(str(e).split()).split('. ')[0][:160] or type(e).__name__}")
        if not isinstance(flow, np.ndarray) or flow.shape != (self.height, self.width, 2):
            return self._damaged(p, f"shape {getattr(flow, 'shape', None)}, expected {(self.height, self.width, 2)}")
        flow = flow.astype(np.float32)
        if not np.isfinite(flow).all():
            return self._damaged(p, "holds NaN or infinite values")
        return flow

    @staticmethod
    def _damaged(path: Path, why: str) -> None:
        log.warning("recomputing damaged flow cache file %s (%s)", path, why)
        return None

    def expected_size(self) -> int:
        """Bytes of an intact entry (the .npy header plus H x W x 2 float16)."""
        if not hasattr(self, "_expected_size"):
            import io

            buf = io.BytesIO()
            np.save(buf, np.zeros((self.height, self.width, 2), np.float16), allow_pickle=False)
            self._expected_size = buf.tell()
        return self._expected_size

    def looks_intact(self, path: Path) -> bool:
        """Cheap check (its size) of an entry ``savo prepare`` finds: False for a missing or
        truncated file (prepare then recomputes it, saying so)."""
        try:
            size = path.stat().st_size
        except OSError:
            return False
        if size != self.expected_size():
            log.warning(
                "recomputing damaged flow cache file %s (%d bytes, an intact one has %d)",
                path, size, self.expected_size(),
            )
            return False
        return True

    def save(self, sequence: str, prev_id: int, next_id: int, signature: str, flow: np.ndarray) -> None:
        """Store (H, W, 2) normalised flow atomically."""
        if flow.shape != (self.height, self.width, 2):
            raise ValueError(f"FlowCache.save: flow must be {(self.height, self.width, 2)}, got {flow.shape}")
        if not self._meta_written:
            meta_path = self.dir / "meta.json"
            if not meta_path.is_file():
                atomic_write_json(meta_path, self.meta)
            self._meta_written = True
        with atomic_open(self.path(sequence, prev_id, next_id, signature), "wb") as f:
            np.save(f, flow.astype(np.float16), allow_pickle=False)
