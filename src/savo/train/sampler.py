"""The deterministic, resumable, shardable order in which training clips are visited.

Epoch ``e`` visits the clips in the permutation drawn from ``derive_seed(seed, e)``; the
permutation is padded (by wrapping round) to a multiple of ``world_size`` and rank ``r``
takes every ``world_size``-th entry starting at ``r`` (what ``DistributedSampler`` does),
then cuts its share into batches of ``batch_size`` (a last partial batch is dropped, so
every rank runs the same number of steps). The position is ``(epoch, batch_in_epoch)``:
saving it in a checkpoint and starting from it again reproduces exactly the batches an
uninterrupted run would have seen.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Iterator

import torch

from savo.errors import SavoError
from savo.train.rng import derive_seed


@dataclass
class SamplerPosition:
    epoch: int = 0
    batch_in_epoch: int = 0  # batches of this epoch already consumed


class EpochBatchSampler:
    """Batches of clip indices for one rank; iterate with :meth:`batches_from`.

    ``batch_size`` is per process: the global batch of a ``torchrun`` job is
    ``batch_size * world_size``.
    """

    def __init__(self, num_items: int, batch_size: int, seed: int, rank: int = 0, world_size: int = 1):
        if num_items <= 0:
            raise SavoError("the training set is empty: no clip of data.seq_len frames fits in any sequence")
        if batch_size <= 0:
            raise SavoError(f"optim.batch_size must be positive, got {batch_size}")
        if not 0 <= rank < world_size:
            raise ValueError(f"rank {rank} outside world of size {world_size}")
        self.num_items = num_items
        self.batch_size = batch_size
        self.seed = seed
        self.rank = rank
        self.world_size = world_size
        per_rank = -(-num_items // world_size)  # ceil: the permutation is padded for sharding
        self.batches_per_epoch = per_rank // batch_size
        if self.batches_per_epoch == 0:
            raise SavoError(
                f"the training set has {num_items} clips, fewer than one batch of {batch_size} "
                f"per process ({world_size} process(es)); lower optim.batch_size or add data"
            )

    def epoch_indices(self, epoch: int) -> list[int]:
        """This rank's clip indices of ``epoch``, in visiting order (whole batches only)."""
        g = torch.Generator().manual_seed(derive_seed(self.seed, epoch))
        perm = torch.randperm(self.num_items, generator=g).tolist()
        total = -(-self.num_items // self.world_size) * self.world_size
        perm = (perm * (total // len(perm) + 1))[:total]
        mine = perm[self.rank :: self.world_size]
        return mine[: self.batches_per_epoch * self.batch_size]

    def epoch_batches(self, epoch: int, start: int = 0) -> list[list[int]]:
        """Batches ``start ..`` of ``epoch``."""
        idx = self.epoch_indices(epoch)
        b = self.batch_size
        return [idx[i * b : (i + 1) * b] for i in range(start, self.batches_per_epoch)]

    def batches_from(self, position: SamplerPosition) -> Iterator[tuple[SamplerPosition, list[int]]]:
        """Endless ``(position after this batch, batch)`` pairs starting at ``position``."""
        epoch, start = position.epoch, position.batch_in_epoch
        while True:
            for i, batch in enumerate(self.epoch_batches(epoch, start), start=start + 1):
                yield SamplerPosition(epoch, i), batch
            epoch, start = epoch + 1, 0

    def state(self, position: SamplerPosition) -> dict:
        """Checkpoint form of ``position``, with what is needed to re-map it to another setup."""
        return {
            **asdict(position),
            "seed": self.seed,
            "batch_size": self.batch_size,
            "world_size": self.world_size,
            "num_items": self.num_items,
        }

    def position_from_state(self, state: dict) -> SamplerPosition:
        """The position to continue from. A checkpoint of another batch size or number of
        processes continues after the same number of clips of that epoch (the order is then
        no longer the one an uninterrupted run would see)."""
        pos = SamplerPosition(int(state["epoch"]), int(state["batch_in_epoch"]))
        same = (
            state.get("batch_size") == self.batch_size
            and state.get("world_size") == self.world_size
            and state.get("num_items") == self.num_items
        )
        if not same:
            consumed = pos.batch_in_epoch * int(state.get("batch_size", self.batch_size)) * int(
                state.get("world_size", self.world_size)
            )
            pos.batch_in_epoch = min(consumed // (self.batch_size * self.world_size), self.batches_per_epoch)
        if pos.batch_in_epoch >= self.batches_per_epoch:
            pos = SamplerPosition(pos.epoch + 1, 0)
        return pos
