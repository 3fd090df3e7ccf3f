"""Batches for training and validation: one DataLoader over the deterministic sampler.

The training loader draws batches of ``(index, epoch)`` keys from
:class:`savo.train.sampler.EpochBatchSampler`; the dataset derives each item's
augmentation from ``(seed, epoch, index)`` (see :mod:`savo.data.base`), so the batches do
not depend on how many worker processes load them, on which worker loads which item, or
on where a run was resumed. The DataLoader keeps batches in sampler order. Its own
generator is a fixed local one, so creating it never consumes the global torch RNG (which
a resumed run must find exactly as the checkpoint left it). Worker processes seed their
global RNGs from ``(seed, worker id)`` for any library code that might use them.
"""

from __future__ import annotations

import random
from typing import Any, Iterator

import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset

from savo.models.batch import ClipBatch
from savo.train.rng import derive_seed
from savo.train.sampler import EpochBatchSampler, SamplerPosition


class _KeyBatches:
    """Endless batch sampler of ``(index, epoch)`` keys from a position."""

    def __init__(self, sampler: EpochBatchSampler, start: SamplerPosition):
        self.sampler = sampler
        self.start = start

    def __iter__(self) -> Iterator[list[tuple[int, int]]]:
        for pos, batch in self.sampler.batches_from(self.start):
            yield [(i, pos.epoch) for i in batch]


def _seed_worker(worker_id: int) -> None:
    info = torch.utils.data.get_worker_info()
    seed = int(info.seed) & 0x7FFFFFFF if info is not None else worker_id
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)


def _loader_kwargs(num_workers: int, device: torch.device, seed: int) -> dict[str, Any]:
    kwargs: dict[str, Any] = {
        "num_workers": max(0, int(num_workers)),
        "pin_memory": device.type == "cuda",
        "generator": torch.Generator().manual_seed(derive_seed(seed, 0x5EED)),
    }
    if kwargs["num_workers"] > 0:
        kwargs["worker_init_fn"] = _seed_worker
        kwargs["prefetch_factor"] = 2
        kwargs["persistent_workers"] = False
    return kwargs


def to_device(batch: ClipBatch, device: torch.device) -> ClipBatch:
    """Tensors of a batch on ``device`` (non-blocking from pinned memory); the rest as is."""
    nb = device.type == "cuda"
    moved = {k: (v.to(device, non_blocking=nb) if isinstance(v, torch.Tensor) else v) for k, v in batch.items()}
    return moved  # type: ignore[return-value]  # the same keys


def train_batches(
    dataset: Dataset,
    sampler: EpochBatchSampler,
    start: SamplerPosition,
    num_workers: int,
    device: torch.device,
    seed: int,
) -> Iterator[tuple[SamplerPosition, ClipBatch]]:
    """Endless ``(position after the batch, batch on device)`` from ``start``."""
    loader = DataLoader(dataset, batch_sampler=_KeyBatches(sampler, start), **_loader_kwargs(num_workers, device, seed))
    positions = (pos for pos, _ in sampler.batches_from(start))
    data = iter(loader)
    try:
        for pos in positions:
            yield pos, to_device(next(data), device)
    finally:
        # Shut worker processes down now rather than at garbage collection.
        shutdown = getattr(data, "_shutdown_workers", None)
        if shutdown is not None:
            shutdown()


def val_batches(
    dataset: Dataset,
    indices: list[int],
    batch_size: int,
    num_workers: int,
    device: torch.device,
    seed: int,
) -> Iterator[ClipBatch]:
    """The validation clips ``indices`` (epoch 0, un-augmented) in batches, on device."""
    batches = [[(i, 0) for i in indices[k : k + batch_size]] for k in range(0, len(indices), batch_size)]
    workers = min(max(0, int(num_workers)), len(batches))
    loader = DataLoader(dataset, batch_sampler=batches, **_loader_kwargs(workers, device, seed))
    for batch in loader:
        yield to_device(batch, device)
