"""The engine's second thread and the split of the CPU cores between it and the networks.

The geometric stage (OpenCV) and the networks (torch) both release the GIL, so the stage's
flow and essential matrix run on one worker thread while the networks run on the caller's.
"""

from __future__ import annotations

import contextlib
import os
from concurrent.futures import ThreadPoolExecutor

import torch

__all__ = ["give_geometry_a_core", "one_blas_thread", "Worker"]


@contextlib.contextmanager
def give_geometry_a_core(enabled: bool = True):
    """While the block runs, leave one CPU core to the geometric stage's thread: torch's
    intra-op threads one fewer than the cores (at least one), OpenCV's pool one thread and
    the OpenBLAS of numpy and OpenCV one thread, so the networks and the geometry each keep
    a core instead of preempting each other (numpy's small products in the geometry, spread
    over threads that wait for busy cores, made the default path 1.2x slower on 2 cores).
    The thread counts are process-wide; they are put back when the block ends."""
    import cv2

    before = torch.get_num_threads(), cv2.getNumThreads()
    blas = contextlib.nullcontext()
    if enabled:
        torch.set_num_threads(max(1, (os.cpu_count() or 2) - 1))
        cv2.setNumThreads(1)
        blas = one_blas_thread()
    try:
        with blas:
            yield
    finally:
        torch.set_num_threads(before[0])
        cv2.setNumThreads(before[1])


def one_blas_thread():
    """A context in which the OpenBLAS libraries loaded (numpy's, OpenCV's) run on one thread:
    the geometry's products are small (a window's bundle adjustment is 4x faster so on a
    loaded 2-core machine); torch's own OpenMP pool is left to ``torch.set_num_threads``."""
    from threadpoolctl import ThreadpoolController

    return ThreadpoolController().select(internal_api="openblas").limit(limits=1)


class Worker:
    """One lazily started worker thread (``savo-flow``): :meth:`submit` runs a call on it."""

    def __init__(self):
        self._pool: ThreadPoolExecutor | None = None

    def submit(self, fn, *args):
        if self._pool is None:
            self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="savo-flow")
        return self._pool.submit(fn, *args)

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True)
            self._pool = None
