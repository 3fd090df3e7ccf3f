"""The flow Encoder C of Sec. 3.1: c_t = C(F(I_{t-1}, I_t)).

Same architecture as the encoding part of DepthNet (6 stride-2 Conv-BN-ReLU layers),
followed by global average pooling and a linear output layer to the code size (128 in the
paper, ``model.code_dim``). The flow is the data loader's optical flow divided by (W, H),
so the code does not depend on the image size; it enters the first layer multiplied by
:data:`FLOW_INPUT_GAIN` (in per cent of the image size), so its values are of order 1:
at the raw scale (a 0.6 px turn at 192 px is 0.003) the first layer's responses were as
small as BatchNorm's epsilon, and a network without BatchNorm would start blind to them.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn

from savo.models.layers import ConvEncoder, Norm
from savo.utils.shapes import check_shape

__all__ = ["FlowEncoder", "FLOW_INPUT_GAIN"]

#: Factor of the normalised flow at the input of the networks that read it.
FLOW_INPUT_GAIN = 100.0


class FlowEncoder(nn.Module):
    """flows (B, 2, H, W) -> codes (B, code_dim)."""

    def __init__(self, channels: Sequence[int], code_dim: int = 128, norm: Norm = "batch"):
        super().__init__()
        self.code_dim = code_dim
        self.encoder = ConvEncoder(2, channels, norm=norm)
        self.to_code = nn.Linear(self.encoder.channels[-1], code_dim)

    def forward(self, flow: torch.Tensor) -> torch.Tensor:
        check_shape("flow", flow, ("B", 2, "H", "W"), "FlowEncoder")
        features = self.encoder(FLOW_INPUT_GAIN * flow)[-1]
        return self.to_code(features.mean(dim=(2, 3)))
