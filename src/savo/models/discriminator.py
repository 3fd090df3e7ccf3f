"""The conditional Discriminator of Sec. 3.5: D(I_hat_t | I_t).

Same architecture as the encoding part of DepthNet (6 stride-2 Conv-BN-ReLU layers) on
the candidate image concatenated with the conditioning image (6 channels), then global
average pooling and a linear output layer giving one logit per image (the probability of
being real is its sigmoid). A single global logit, not a PatchGAN map: the paper's
D outputs "a probability of authenticity" per image, and the 6 stride-2 layers already
give every output a receptive field covering most of a 128x416 image.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn

from savo.models.depth_net import IMAGE_MEAN, IMAGE_STD
from savo.models.layers import ConvEncoder
from savo.utils.shapes import check_shape

__all__ = ["Discriminator"]


class Discriminator(nn.Module):
    """candidate (B, 3, H, W), condition (B, 3, H, W) -> logits (B, 1)."""

    def __init__(self, channels: Sequence[int]):
        super().__init__()
        self.encoder = ConvEncoder(6, channels)
        self.classify = nn.Linear(self.encoder.channels[-1], 1)

    def forward(self, candidate: torch.Tensor, condition: torch.Tensor) -> torch.Tensor:
        dims = check_shape("candidate", candidate, ("B", 3, "H", "W"), "Discriminator")
        check_shape("condition", condition, ("B", 3, "H", "W"), "Discriminator", dims, context=" like candidate")
        x = torch.cat([candidate, condition], 1)
        features = self.encoder((x - IMAGE_MEAN) / IMAGE_STD)[-1]
        return self.classify(features.mean(dim=(2, 3)))
