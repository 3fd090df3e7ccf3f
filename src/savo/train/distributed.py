"""Multi-process training: device choice, process group, gradient/metric reductions.

Launch with ``torchrun`` (single node: ``torchrun --standalone --nproc_per_node N -m
savo.cli.main train ...``; multi-node: the usual ``--nnodes/--node_rank/--rdzv_*``). The
environment variables torchrun sets (``WORLD_SIZE``, ``RANK``, ``LOCAL_RANK``) switch this
module on; without them everything is a single process and every helper is a no-op.

- Backend: NCCL when training on CUDA, gloo on CPUs.
- ``optim.batch_size`` is per process; the global batch is ``batch_size * WORLD_SIZE``.
- The generator is wrapped in ``DistributedDataParallel``. The discriminator is not (the
  GAN step runs it inside the generator's loss with frozen weights, and the loss may call
  it more than once per backward, which DDP's hooks do not allow): its gradients are
  averaged with :func:`all_reduce_gradients` and its BatchNorm buffers re-broadcast from
  rank 0 after each update, which keeps it identical on every rank.
- Only rank 0 writes logs and checkpoints.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Any, Iterable

import torch
import torch.distributed as dist

from savo.errors import SavoError


@dataclass
class DistContext:
    rank: int = 0
    world_size: int = 1
    local_rank: int = 0
    device: torch.device = torch.device("cpu")
    backend: str | None = None

    @property
    def distributed(self) -> bool:
        return self.world_size > 1

    @property
    def is_main(self) -> bool:
        return self.rank == 0


def resolve_device(spec: str, local_rank: int = 0) -> torch.device:
    """``auto`` (CUDA when available, else CPU), ``cpu``, ``cuda`` (this process's GPU under
    torchrun) or ``cuda:N``. A CUDA device on a machine without one is a SavoError."""
    spec = (spec or "auto").strip().lower()
    if spec == "auto":
        spec = "cuda" if torch.cuda.is_available() else "cpu"
    if spec == "cpu":
        return torch.device("cpu")
    if spec.startswith("cuda"):
        if not torch.cuda.is_available():
            raise SavoError(f"device {spec!r} requested but CUDA is not available (use --device cpu)")
        if spec == "cuda":
            return torch.device("cuda", local_rank % max(1, torch.cuda.device_count()))
        try:
            index = int(spec.split(":", 1)[1])
        except (IndexError, ValueError):
            raise SavoError(f"device {spec!r}: expected cuda or cuda:N") from None
        if index >= torch.cuda.device_count():
            raise SavoError(f"device {spec!r}: only {torch.cuda.device_count()} CUDA device(s) present")
        return torch.device("cuda", index)
    raise SavoError(f"device {spec!r}: expected auto, cpu, cuda or cuda:N")


def init_distributed(device_spec: str) -> DistContext:
    """Join the process group when launched by torchrun; pick this process's device."""
    world_size = int(os.environ.get("WORLD_SIZE", "1"))
    rank = int(os.environ.get("RANK", "0"))
    local_rank = int(os.environ.get("LOCAL_RANK", "0"))
    device = resolve_device(device_spec, local_rank)
    if world_size <= 1:
        return DistContext(device=device)
    if device.type == "cuda":
        torch.cuda.set_device(device)
    backend = "nccl" if device.type == "cuda" else "gloo"
    if not dist.is_initialized():
        dist.init_process_group(backend=backend, **({"device_id": device} if device.type == "cuda" else {}))
    return DistContext(rank, world_size, local_rank, device, backend)


def shutdown(ctx: DistContext) -> None:
    if ctx.distributed and dist.is_initialized():
        dist.destroy_process_group()


def wrap_generator(model: torch.nn.Module, ctx: DistContext) -> torch.nn.Module:
    """DDP around the generator (the same module when single-process)."""
    if not ctx.distributed:
        return model
    from torch.nn.parallel import DistributedDataParallel

    ids = [ctx.device.index] if ctx.device.type == "cuda" else None
    return DistributedDataParallel(model, device_ids=ids)


def broadcast_module(module: torch.nn.Module, ctx: DistContext, buffers_only: bool = False) -> None:
    """Copy rank 0's parameters (and buffers) into every rank's ``module``."""
    if not ctx.distributed:
        return
    tensors = list(module.buffers()) if buffers_only else list(module.parameters()) + list(module.buffers())
    with torch.no_grad():
        for t in tensors:
            dist.broadcast(t.data, src=0)


def all_reduce_gradients(params: Iterable[torch.nn.Parameter], ctx: DistContext) -> None:
    """Average gradients over ranks (one flat buffer, one collective)."""
    if not ctx.distributed:
        return
    with_grad = [p for p in params if p.grad is not None]
    if not with_grad:
        return
    flat = torch.cat([p.grad.reshape(-1) for p in with_grad])
    dist.all_reduce(flat)
    flat /= ctx.world_size
    offset = 0
    for p in with_grad:
        n = p.grad.numel()
        p.grad.copy_(flat[offset : offset + n].view_as(p.grad))
        offset += n


def any_true(flag: bool, ctx: DistContext) -> bool:
    """True on every rank when it is true on any (so all ranks skip a step together)."""
    if not ctx.distributed:
        return flag
    t = torch.tensor([1.0 if flag else 0.0], device=ctx.device)
    dist.all_reduce(t, op=dist.ReduceOp.MAX)
    return bool(t.item() > 0)


def mean_scalars(values: dict[str, float], ctx: DistContext) -> dict[str, float]:
    """The mean over ranks of each scalar (every rank must pass the same keys)."""
    if not ctx.distributed or not values:
        return values
    keys = sorted(values)
    t = torch.tensor([float(values[k]) for k in keys], dtype=torch.float64, device=ctx.device)
    dist.all_reduce(t)
    t /= ctx.world_size
    return dict(zip(keys, t.tolist()))


def gather_objects(obj: Any, ctx: DistContext) -> list[Any]:
    """Every rank's ``obj`` (a list in rank order; ``[obj]`` when single-process)."""
    if not ctx.distributed:
        return [obj]
    out: list[Any] = [None] * ctx.world_size
    dist.all_gather_object(out, obj)
    return out


def barrier(ctx: DistContext) -> None:
    if ctx.distributed:
        dist.barrier()
