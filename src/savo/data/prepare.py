"""``savo prepare``: fill the flow cache (:mod:`savo.data.flow_cache`) with all cores.

The job builds the train and val datasets of a config (:func:`savo.data.factory.build_dataset`)
and computes the optical flow (``data.flow_method``) of every frame pair their clips use, in a pool of
``spawn``-ed worker processes, into the cache those datasets read. It lives apart from the
cache store so that the store (used by every dataset) does not depend on the dataset
factory (which depends on the datasets).
"""

from __future__ import annotations

import multiprocessing
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from savo.data.base import SPLITS
from savo.data.factory import build_dataset
from savo.data.flow import dense_flow, normalise_flow, to_grey
from savo.data.flow_cache import FlowCache
from savo.errors import ConfigError

__all__ = ["prepare_flow_cache", "PrepareResult"]

_WORKER_DATASETS: list = []


def _init_worker(datasets: list) -> None:
    import cv2

    global _WORKER_DATASETS
    _WORKER_DATASETS = datasets
    cv2.setNumThreads(1)  # one process per core already (safe: spawned, not forked)


def _fill_chunk(task: tuple[int, str, list[tuple[int, int]]]) -> tuple[int, int]:
    """Compute the missing flows of a run of pairs of one sequence: (computed, pairs)."""
    index, seq, pairs = task
    ds = _WORKER_DATASETS[index]
    cache: FlowCache = ds.flow_cache
    greys: dict[int, np.ndarray] = {}
    computed = 0
    for a, b in pairs:
        sig = ds.pair_signature(seq, a, b)
        path = cache.path(seq, a, b, sig)
        if path.exists() and cache.looks_intact(path):
            continue
        for f in (a, b):
            if f not in greys:
                greys[f] = to_grey(ds.resized_frame(seq, f))
        flow = normalise_flow(dense_flow(greys[a], greys[b], ds.flow_params), ds.width, ds.height)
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
    from tqdm import tqdm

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
