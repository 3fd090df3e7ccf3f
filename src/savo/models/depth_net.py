"""DepthNet D of Sec. 3.3: D_t = D(I_t, c'_t).

The image goes through the 6-layer stride-2 encoder; the refined code (when the model
uses codes) is tiled over the bottleneck and concatenated to it; a decoder with skip
connections predicts a sigmoid disparity at ``num_scales`` scales (4 in the paper).
The sigmoid ``s`` maps to disparity ``1/max_depth + (1/min_depth - 1/max_depth) * s``
and depth is its inverse, so depth always lies in [min_depth, max_depth].
``init_depth`` sets the output layers' bias so that an untrained net predicts about that
depth (otherwise the sigmoid starts at its midpoint, about ``2 * min_depth``). Monocular
training keeps the scale it starts with (only depth / translation is observed), so the
start decides how much nearer than the typical scene the net can ever see: from the
midpoint, only 2x (sigmoid 1); from ``init_depth = 20 * min_depth``, 20x.
Without a code (``code_dim=None``) it is the single-view DepthNet of the baseline, with
no code parameters.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from torch import nn

from savo.models.layers import ConvEncoder, Norm, SkipDecoder, tile_code
from savo.utils.shapes import check_shape

__all__ = ["DepthNet", "disp_to_depth", "initial_logit", "IMAGE_MEAN", "IMAGE_STD"]

# Images in [0, 1] are centred before the first layer (values of monodepth2).
IMAGE_MEAN = 0.45
IMAGE_STD = 0.225


def disp_to_depth(sigmoid: torch.Tensor, min_depth: float, max_depth: float) -> tuple[torch.Tensor, torch.Tensor]:
    """Sigmoid output in [0, 1] -> (disparity in [1/max, 1/min], depth in [min, max])."""
    min_disp, max_disp = 1.0 / max_depth, 1.0 / min_depth
    disp = min_disp + (max_disp - min_disp) * sigmoid
    return disp, 1.0 / disp


def initial_logit(depth: float, min_depth: float, max_depth: float) -> float:
    """The sigmoid logit whose :func:`disp_to_depth` is ``depth``.

    >>> round(initial_logit(0.2, 0.01, 100.0), 3)  # sigmoid 0.0499: 1/0.2 = 0.01 + 99.99 * 0.0499
    -2.946
    """
    min_disp, max_disp = 1.0 / max_depth, 1.0 / min_depth
    s = (1.0 / depth - min_disp) / (max_disp - min_disp)
    return math.log(s / (1.0 - s))


class DepthNet(nn.Module):
    """image (B, 3, H, W), code (B, D) or None ->
    (disps, depths), lists of num_scales tensors (B, 1, ceil(H/2^s), ceil(W/2^s)), finest first."""

    def __init__(
        self,
        channels: Sequence[int],
        code_dim: int | None = 128,
        num_scales: int = 4,
        min_depth: float = 0.1,
        max_depth: float = 100.0,
        norm: Norm = "batch",
        init_depth: float | None = None,
    ):
        super().__init__()
        if not 0 < min_depth < max_depth:
            raise ValueError(f"DepthNet: need 0 < min_depth < max_depth, got {min_depth}, {max_depth}")
        if init_depth is not None and not min_depth < init_depth < max_depth:
            raise ValueError(f"DepthNet: init_depth must lie between min_depth and max_depth, got {init_depth}")
        self.code_dim = code_dim
        self.num_scales = num_scales
        self.min_depth = min_depth
        self.max_depth = max_depth
        self.encoder = ConvEncoder(3, channels, norm=norm)
        bottleneck = self.encoder.channels[-1] + (code_dim or 0)
        self.decoder = SkipDecoder(bottleneck, self.encoder.channels, num_scales, norm=norm)
        if init_depth is not None:
            logit = initial_logit(init_depth, min_depth, max_depth)
            with torch.no_grad():
                for out in self.decoder.outputs.values():
                    out.bias.fill_(logit)

    def encode(self, image: torch.Tensor) -> list[torch.Tensor]:
        """The encoder half: image (B, 3, H, W) -> the 6 feature maps (no code needed, so an
        online engine can run it while the flow of the frame is still being computed)."""
        check_shape("image", image, ("B", 3, "H", "W"), "DepthNet")
        return self.encoder((image - IMAGE_MEAN) / IMAGE_STD)

    def forward(
        self,
        image: torch.Tensor,
        code: torch.Tensor | None = None,
        features: list[torch.Tensor] | None = None,
    ) -> tuple[list[torch.Tensor], list[torch.Tensor]]:
        """``features``: :meth:`encode` of this ``image``, if already computed."""
        dims = check_shape("image", image, ("B", 3, "H", "W"), "DepthNet")
        if (code is None) != (self.code_dim is None):
            raise ValueError(
                "DepthNet: " + ("this net takes a code (B, D)" if code is None else "this net was built without a code")
            )
        if features is None:
            features = self.encode(image)
        bottleneck = features[-1]
        if code is not None:
            check_shape("code", code, ("B", self.code_dim), "DepthNet", dims)
            h, w = bottleneck.shape[-2:]
            bottleneck = torch.cat([bottleneck, tile_code(code.to(bottleneck.dtype), h, w)], 1)
        logits = self.decoder(bottleneck, features[:-1], tuple(image.shape[-2:]))
        disps, depths = [], []
        for logit in logits:
            # float32 from here on: under bf16 autocast 1/disp would keep only ~3 digits.
            disp, depth = disp_to_depth(torch.sigmoid(logit.float()), self.min_depth, self.max_depth)
            disps.append(disp)
            depths.append(depth)
        return disps, depths
