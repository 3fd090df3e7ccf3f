"""The generator's losses for a clip whose only informative output is its motion ``T``
(perfect warps, flat depth): how the motion priors' weighted terms enter ``total``."""

from __future__ import annotations

import torch

from savo.losses.total import compute_generator_losses
from savo.models.outputs import SequenceOutputs


def losses_of_motion(T: torch.Tensor, cfg, steps: tuple[int, ...]) -> dict[int, dict[str, torch.Tensor]]:
    """``compute_generator_losses`` at each training step of ``steps`` for one 3-frame clip
    (64x64) with consecutive motions ``T`` (1, 2, 4, 4) and warps equal to their targets."""
    images = torch.rand(1, 3, 3, 64, 64)
    outputs = SequenceOutputs(
        disp=[torch.ones(1, 3, 1, 64, 64)],
        depth=[torch.ones(1, 3, 1, 64, 64)],
        pose_vec=torch.zeros(1, 2, 6),
        T=T,
        warped=[images[:, 1:]],
        valid=[torch.ones(1, 2, 1, 64, 64)],
    )
    return {s: compute_generator_losses(outputs, {"images": images}, cfg, step=s) for s in steps}
