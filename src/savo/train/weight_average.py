"""Exponential moving average of the generator's weights (``optim.ema_decay``; 0 = off).

A run of a few hundred steps at a constant learning rate ends on a noisy iterate: in the
CPU preset two checkpoints 20 steps apart differed 1.4x in snippet rotation error
(docs/deviations.md). The average ``w_ema <- d w_ema + (1 - d) w`` after every good step
(float tensors, BatchNorm statistics included; integer buffers copied) smooths that noise
out without slowing the training weights down. The effective decay ramps up as
``min(d, (1 + n) / (10 + n))`` after ``n`` updates, so the early average is not dominated
by the random initialisation.

Checkpoints hold it as ``model_ema``; inference and ``--init`` use it when it is there
(:func:`savo.checkpoint_io.inference_weights`); validation and resumed training use the
training weights ``model``.
"""

from __future__ import annotations

import torch

__all__ = ["WeightAverage"]


class WeightAverage:
    """The moving average of ``model``'s state dict, started from its current weights."""

    def __init__(self, model: torch.nn.Module, decay: float):
        if not 0.0 < decay < 1.0:
            raise ValueError(f"WeightAverage: decay must be in (0, 1), got {decay}")
        self.decay = float(decay)
        self.updates = 0
        self.shadow = {k: v.detach().clone() for k, v in model.state_dict().items()}

    @torch.no_grad()
    def update(self, model: torch.nn.Module) -> None:
        """One step of the average towards ``model``'s current weights."""
        d = min(self.decay, (1.0 + self.updates) / (10.0 + self.updates))
        for name, value in model.state_dict().items():
            average = self.shadow[name]
            if average.is_floating_point():
                average.lerp_(value.detach().to(average.dtype), 1.0 - d)
            else:
                average.copy_(value)
        self.updates += 1

    def state_dict(self) -> dict[str, torch.Tensor]:
        """The averaged weights (a ``SequenceModel`` state dict), plus nothing else."""
        return {k: v.detach().clone() for k, v in self.shadow.items()}

    def load(self, weights: dict[str, torch.Tensor], updates: int) -> None:
        """Restore a saved average (``weights`` from :meth:`state_dict`, ``updates`` done)."""
        missing = set(self.shadow) ^ set(weights)
        if missing:
            raise ValueError(f"WeightAverage: saved average does not fit the model ({len(missing)} keys differ)")
        for k, v in weights.items():
            self.shadow[k].copy_(v)
        self.updates = int(updates)
