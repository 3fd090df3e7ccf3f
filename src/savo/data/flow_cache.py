"""On-disk cache of the Farneback flows of un-augmented frames (filled by ``savo prepare``).

A cached flow is only valid for the exact images it was computed from, so the cache is
used only where a dataset serves frames without augmentation (validation, evaluation,
``data.augment=false`` training); augmented training clips always compute their flow on
the augmented frames.

Layout: ``<data.flow_cache>/<key>/<sequence>/<prev>_<next>-<sig>.npy`` where

- ``key`` hashes everything that changes the flow of a frame pair: the dataset's identity
  (kind, resolved root, camera, ...), the network size ``H x W``, the Farneback parameters,
  the storage format and a format version (``meta.json`` beside records them);
- ``sig`` hashes the size and modification time of the two source files, so a re-rendered
  or replaced image never reuses a stale flow.

Each file is (H, W, 2) float16 flow already divided by (W, H) (about 0.2 MB at 128x416);
float16 keeps it to ~1e-3 relative precision, below Farneback's own error. Files are
written atomically, so concurrent DataLoader workers or ``prepare`` processes may fill
the same cache.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from savo.data.flow import FarnebackParams
from savo.utils.atomic import atomic_open, atomic_write_json

__all__ = ["FlowCache", "source_signature", "prepare_flow_cache", "PrepareResult"]

CACHE_VERSION = 1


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

    def __init__(self, root: str | Path, identity: dict, height: int, width: int, params: FarnebackParams):
        self.meta = {
            "version": CACHE_VERSION,
            "dataset": identity,
            "height": int(height),
            "width": int(width),
            "farneback": params.as_dict(),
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
        """(H, W, 2) float32 normalised flow, or None on a miss (or an unreadable entry)."""
        p = self.path(sequence, prev_id, next_id, signature)
        try:
            flow = np.load(p, allow_pickle=False)
        except (OSError, ValueError):
            return None
        if flow.shape != (self.height, self.width, 2):
            return None
        return flow.astype(np.float32)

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


# --------------------------------------------------------------------- savo prepare
_WORKER_DATASETS: list = []


def _init_worker(datasets: list) -> None:
    import cv2

    global _WORKER_DATASETS
    _WORKER_DATASETS = datasets
    cv2.setNumThreads(1)  # one process per core already (safe: spawned, not forked)


def _fill_chunk(task: tuple[int, str, list[tuple[int, int]]]) -> tuple[int, int]:
    """Compute the missing flows of a run of pairs of one sequence: (computed, pairs)."""
    from savo.data.flow import farneback_flow, normalise_flow, to_grey

    index, seq, pairs = task
    ds = _WORKER_DATASETS[index]
    cache: FlowCache = ds.flow_cache
    greys: dict[int, np.ndarray] = {}
    computed = 0
    for a, b in pairs:
        sig = ds.pair_signature(seq, a, b)
        if cache.path(seq, a, b, sig).is_file():
            continue
        for f in (a, b):
            if f not in greys:
                greys[f] = to_grey(ds.resized_frame(seq, f))
        flow = normalise_flow(farneback_flow(greys[a], greys[b], ds.flow_params), ds.width, ds.height)
        cache.save(seq, a, b, sig, flow)
        computed += 1
        for f in [f for f in greys if f < a]:  # pairs are sorted: older frames are done
            del greys[f]
    return computed, len(pairs)


@dataclass
class PrepareResult:
    pairs: int  # frame pairs the clips of both splits use
    computed: int  # flows computed now (the rest were cached already)
    cache_dir: Path


def prepare_flow_cache(cfg, workers: int | None = None, progress: bool | None = None, chunk: int = 64) -> PrepareResult:
    """Fill ``data.flow_cache`` with the flows of every frame pair of the train and val clips.

    Frames are the un-augmented network-size ones (what validation, evaluation and
    ``augment=false`` training read). ``workers`` processes (default: all cores) each
    take runs of ``chunk`` consecutive pairs, so every frame is decoded about once.
    ``progress``: None shows the tqdm bar on a terminal only.
    """
    global _WORKER_DATASETS
    import multiprocessing

    from tqdm import tqdm

    from savo.data.base import SPLITS
    from savo.data.factory import build_dataset
    from savo.errors import ConfigError

    if not cfg.data.flow_cache:
        raise ConfigError("data.flow_cache is not set: set data.flow_cache=DIR (where the flows are stored)")
    datasets, tasks = [], []
    for split in SPLITS:
        ds = build_dataset(cfg, split, with_flow=True, augment=False, allow_empty=True)
        datasets.append(ds)
        for seq, pairs in ds.flow_pairs().items():
            for i in range(0, len(pairs), chunk):
                tasks.append((len(datasets) - 1, seq, pairs[i : i + chunk]))
    total = sum(len(t[2]) for t in tasks)
    workers = max(1, int(workers or os.cpu_count() or 1))
    computed = 0
    with tqdm(total=total, unit="pair", desc="flow cache", disable=(None if progress is None else not progress)) as bar:
        if workers == 1 or len(tasks) <= 1:
            _WORKER_DATASETS = datasets  # in this process: OpenCV keeps its threads
            results = map(_fill_chunk, tasks)
            for done, n in results:
                computed += done
                bar.update(n)
        else:
            # spawn, not fork: a forked child must not touch OpenCV's thread pool (see savo.data.flow)
            ctx = multiprocessing.get_context("spawn")
            with ctx.Pool(workers, initializer=_init_worker, initargs=(datasets,)) as pool:
                for done, n in pool.imap_unordered(_fill_chunk, tasks):
                    computed += done
                    bar.update(n)
    return PrepareResult(pairs=total, computed=computed, cache_dir=datasets[0].flow_cache.dir)
