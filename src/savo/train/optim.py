"""Optimisers and learning-rate schedule of Sec. 4.1.

- Generator networks (FlowEncoder, CodeLSTM, DepthNet, PoseMaskNet): Adam with
  ``(optim.beta1, optim.beta2)`` = (0.9, 0.99), lr ``optim.lr``.
- Discriminator: SGD with momentum ``optim.disc_momentum``, lr ``optim.disc_lr`` (the
  paper follows WGAN's advice to use plain SGD for it).
- Both: L2 weight decay ``optim.weight_decay`` (3e-4; classic coupled decay, as Adam's
  ``weight_decay`` in the PyTorch of the paper's time) and a step schedule on iterations,
  lr x ``optim.lr_gamma`` every ``optim.lr_step`` iterations (halved every 15k).
- ``optim.decoupled_weight_decay``: the generator's Adam becomes AdamW (decay ``lr * wd * w``
  applied beside the normalised step). With coupled decay, a parameter whose gradient is
  much smaller than ``wd * w`` - the pose head's, whose gradient is scaled by
  ``model.pose_scale`` = 0.01 - is driven to 0 at the full Adam step size (about ``lr`` per
  step), whatever the loss says: it shrank the predicted turns (docs/deviations.md).
- ``optim.anneal_fraction`` (off in the paper preset): over the last fraction of the run both
  learning rates fall along a half cosine to ``optim.anneal_min`` x the scheduled value
  (:func:`anneal_factor`): a time-budgeted run (``savo demo``) otherwise ends at the full
  rate, where consecutive checkpoints still differ widely (docs/deviations.md).
"""

from __future__ import annotations

import math
from contextlib import contextmanager
from typing import Iterable, Iterator

import torch

from savo.config import OptimConfig


def generator_parameters(model: torch.nn.Module) -> list[torch.nn.Parameter]:
    """Trainable parameters of the generator networks (a ``discriminator`` child excluded)."""
    return [p for n, p in model.named_parameters() if p.requires_grad and not n.startswith("discriminator.")]


# ``foreach=True`` everywhere: PyTorch picks the multi-tensor kernels by itself only on CUDA;
# on the CPU they give the same values as the per-parameter loop, 2.3x faster (10 -> 4.3 ms
# a generator step at the CPU preset).


def build_generator_optimizer(params: Iterable[torch.nn.Parameter], cfg: OptimConfig) -> torch.optim.Adam:
    """Adam (AdamW with ``cfg.decoupled_weight_decay``) over ``params``."""
    if cfg.decoupled_weight_decay:
        return torch.optim.AdamW(
            list(params), lr=cfg.lr, betas=(cfg.beta1, cfg.beta2), weight_decay=cfg.weight_decay, foreach=True
        )
    return torch.optim.Adam(list(params), lr=cfg.lr, betas=(cfg.beta1, cfg.beta2), weight_decay=cfg.weight_decay, foreach=True)


def build_discriminator_optimizer(params: Iterable[torch.nn.Parameter], cfg: OptimConfig) -> torch.optim.SGD:
    return torch.optim.SGD(
        list(params), lr=cfg.disc_lr, momentum=cfg.disc_momentum, weight_decay=cfg.weight_decay, foreach=True
    )


def build_scheduler(optimizer: torch.optim.Optimizer, cfg: OptimConfig) -> torch.optim.lr_scheduler.StepLR:
    """StepLR stepped once per iteration: lr is multiplied by ``lr_gamma`` every ``lr_step``."""
    return torch.optim.lr_scheduler.StepLR(optimizer, step_size=max(1, cfg.lr_step), gamma=cfg.lr_gamma)


def anneal_factor(progress: float, fraction: float, min_factor: float) -> float:
    """Multiplier of the scheduled learning rate at ``progress`` in [0, 1] of the run.

    1 until ``1 - fraction``, then a half cosine down to ``min_factor`` at ``progress = 1``
    (and ``min_factor`` after it); ``fraction = 0`` is always 1.

    >>> anneal_factor(0.5, 0.3, 0.05), anneal_factor(1.0, 0.3, 0.05), anneal_factor(0.85, 0.3, 0.0)
    (1.0, 0.05, 0.5)
    """
    if fraction <= 0.0:
        return 1.0
    t = min(1.0, max(0.0, (progress - (1.0 - fraction)) / fraction))
    return round(min_factor + (1.0 - min_factor) * 0.5 * (1.0 + math.cos(math.pi * t)), 12)


@contextmanager
def scaled_lr(optimizer: torch.optim.Optimizer, factor: float) -> Iterator[None]:
    """Run the optimiser's step at ``factor`` x its groups' lr; the scheduled lr is put back
    afterwards, so the schedule (and a checkpoint's optimiser state) never sees the factor."""
    if factor == 1.0:
        yield
        return
    saved = [group["lr"] for group in optimizer.param_groups]
    for group in optimizer.param_groups:
        group["lr"] = group["lr"] * factor
    try:
        yield
    finally:
        for group, lr in zip(optimizer.param_groups, saved):
            group["lr"] = lr


def current_lr(optimizer: torch.optim.Optimizer) -> float:
    return float(optimizer.param_groups[0]["lr"])


def clip_and_check(params: list[torch.nn.Parameter], max_norm: float | None) -> tuple[float, bool]:
    """Clip the gradients' global L2 norm to ``max_norm`` (None: no clipping).

    Returns ``(norm before clipping, all finite)``; a non-finite norm means some gradient
    holds inf/NaN and the step must be skipped.
    """
    with_grad = [p for p in params if p.grad is not None]
    if not with_grad:
        return 0.0, True
    limit = float("inf") if max_norm is None else float(max_norm)
    norm = torch.nn.utils.clip_grad_norm_(with_grad, limit)
    value = float(norm)
    return value, bool(torch.isfinite(norm))
