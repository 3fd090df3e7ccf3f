"""Building blocks shared by the four networks of Sec. 3 / 4.1.

- :class:`ConvEncoder`: the "encoding part of DepthNet" - 6 stride-2 conv layers, each
  Conv + BatchNorm + ReLU. DepthNet, PoseMaskNet, the flow Encoder and the Discriminator
  all use it (with different input channels).
- :class:`SkipDecoder`: the "deconvolutional" decoder (3x3 conv, nearest upsample to the
  skip's exact size, concat skip, 3x3 conv) that predicts a 1-channel map at several
  scales, used by DepthNet (disparity) and PoseMaskNet (explainability mask).

Spatial sizes: the encoder accepts any H, W (multiples of 32 in practice). Level ``k``
(1..6) has size ``ceil(H / 2^k)`` x ``ceil(W / 2^k)``; at 128x416 the deepest levels are
4x13 and 2x7, so the decoder always resizes to the skip's actual size instead of assuming
exact halving.

No layer assumes a memory layout, so the modules work with ``torch.channels_last``.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
import torch.nn.functional as F
from torch import nn

# The normalisation layers an encoder may use (``model.pose_norm``; ``batch``, ``group``, ``none``)
# and their Literal type are defined with the config (savo.config.NORMS, Norm) and re-exported here.
from savo.config import NORMS, Norm
from savo.utils.shapes import check_shape

__all__ = [
    "ENCODER_LEVELS",
    "ConvEncoder",
    "SkipDecoder",
    "NORMS",
    "Norm",
    "conv_bn_relu",
    "conv_norm_relu",
    "fold_batchnorm",
    "tile_code",
    "check_encoder_channels",
]

#: Number of stride-2 layers in every encoder (Sec. 4.1: "6 convolutional downsampling layers").
ENCODER_LEVELS = 6

#: Kernel sizes of the six encoder layers: larger receptive fields first, as SfMLearner.
ENCODER_KERNELS = (7, 5, 3, 3, 3, 3)


def check_encoder_channels(channels: Sequence[int]) -> list[int]:
    """Validate ``model.encoder_channels`` (6 positive ints) and return it as a list."""
    from savo.errors import ConfigError

    channels = list(channels)
    if len(channels) != ENCODER_LEVELS or not all(isinstance(c, int) and c > 0 for c in channels):
        raise ConfigError(
            f"model.encoder_channels must be {ENCODER_LEVELS} positive integers (one per stride-2 layer), "
            f"got {channels}"
        )
    return channels


def _group_count(channels: int) -> int:
    # 8 channels a group where possible (GroupNorm's paper found 8-32 per group alike).
    for groups in (channels // 8, 4, 2, 1):
        if groups >= 1 and channels % groups == 0:
            return groups
    return 1


def conv_norm_relu(
    in_channels: int, out_channels: int, kernel_size: int = 3, stride: int = 1, norm: Norm = "batch"
) -> nn.Sequential:
    """Conv + normalisation (``batch``, ``group`` or ``none``) + ReLU, 'same' padding."""
    if norm not in NORMS:
        raise ValueError(f"conv_norm_relu: norm must be one of {', '.join(NORMS)}, got {norm!r}")
    layers: list[nn.Module] = [
        nn.Conv2d(in_channels, out_channels, kernel_size, stride, padding=kernel_size // 2, bias=norm == "none")
    ]
    if norm == "batch":
        layers.append(nn.BatchNorm2d(out_channels))
    elif norm == "group":
        layers.append(nn.GroupNorm(_group_count(out_channels), out_channels))
    layers.append(nn.ReLU(inplace=True))
    return nn.Sequential(*layers)


def conv_bn_relu(in_channels: int, out_channels: int, kernel_size: int = 3, stride: int = 1) -> nn.Sequential:
    """Conv (no bias: BatchNorm has one) + BatchNorm + ReLU, 'same' padding."""
    return conv_norm_relu(in_channels, out_channels, kernel_size, stride, "batch")


def fold_batchnorm(module: nn.Module) -> int:
    """Fold every BatchNorm2d that directly follows a Conv2d in an ``nn.Sequential`` (the
    blocks of :func:`conv_norm_relu`) into that convolution, in place; returns how many.

    For inference only: the module must be in eval mode, where BatchNorm is the fixed affine
    map of its running statistics, so ``conv -> bn`` equals one convolution with rescaled
    weights and a bias (same outputs up to float rounding). The BatchNorm becomes an
    ``nn.Identity`` and the block stops being trainable as before, so fold a model you will
    not train further (the online engine folds the model it loads: one element-wise pass
    fewer per layer, 7 % less time a frame for the paper model at 128x416 on a 2-core CPU).
    """
    if module.training:
        raise ValueError("fold_batchnorm: the module is in training mode; BatchNorm folds only in eval mode")
    from torch.nn.utils.fusion import fuse_conv_bn_eval

    folded = 0
    for block in module.modules():
        if not isinstance(block, nn.Sequential):
            continue
        names = list(block._modules)
        for first, second in zip(names, names[1:]):
            conv, norm = block._modules[first], block._modules[second]
            if isinstance(conv, nn.Conv2d) and isinstance(norm, nn.BatchNorm2d) and norm.track_running_stats:
                block._modules[first] = fuse_conv_bn_eval(conv, norm)
                block._modules[second] = nn.Identity()
                folded += 1
    return folded


def tile_code(code: torch.Tensor, height: int, width: int) -> torch.Tensor:
    """(B, D) code -> (B, D, height, width), the code repeated at every position."""
    check_shape("code", code, ("B", "D"), "tile_code")
    return code[:, :, None, None].expand(-1, -1, height, width)


class ConvEncoder(nn.Module):
    """Six stride-2 Conv-BN-ReLU layers; returns the feature map of every level.

    Args:
        in_channels: input channels (3 image, 2 flow, 8 RGBD pair, 6 discriminator pair).
        channels: the 6 output widths (``model.encoder_channels``).
        norm: normalisation of every layer (:data:`NORMS`).
    Forward:
        x (B, in_channels, H, W) -> list of 6 tensors; entry ``k-1`` is (B, channels[k-1],
        ceil(H/2^k), ceil(W/2^k)) for k = 1..6.
    """

    def __init__(self, in_channels: int, channels: Sequence[int], norm: Norm = "batch"):
        super().__init__()
        channels = check_encoder_channels(channels)
        self.in_channels = in_channels
        self.channels = channels
        widths = [in_channels] + channels
        self.layers = nn.ModuleList(
            conv_norm_relu(widths[i], widths[i + 1], ENCODER_KERNELS[i], stride=2, norm=norm)
            for i in range(ENCODER_LEVELS)
        )

    def forward(self, x: torch.Tensor) -> list[torch.Tensor]:
        check_shape("x", x, ("B", self.in_channels, "H", "W"), "ConvEncoder")
        features = []
        for layer in self.layers:
            x = layer(x)
            features.append(x)
        return features


class _UpBlock(nn.Module):
    """3x3 conv at the coarse level, nearest upsample to the skip's size, concat
    [skip, coarser prediction], 3x3 conv (monodepth2's order: the channel-reducing conv
    runs before the upsampling, at a quarter of the cost)."""

    def __init__(self, in_channels: int, out_channels: int, skip_channels: int, extra_channels: int, norm: Norm = "batch"):
        super().__init__()
        self.upconv = conv_norm_relu(in_channels, out_channels, 3, norm=norm)
        self.iconv = conv_norm_relu(out_channels + skip_channels + extra_channels, out_channels, 3, norm=norm)

    def forward(self, x: torch.Tensor, size: tuple[int, int], extras: list[torch.Tensor]) -> torch.Tensor:
        # Upsampling to an explicit size handles odd-sized levels (e.g. 7 -> 13 columns).
        x = F.interpolate(self.upconv(x), size=size, mode="nearest")
        if extras:
            x = torch.cat([x] + extras, 1)
        return self.iconv(x)


class SkipDecoder(nn.Module):
    """Decoder with skip connections predicting 1-channel logits at ``num_scales`` scales.

    Level k (5 down to 0) works at the size of encoder level k (level 0: the input size):
    it upsamples the coarser features, concatenates the encoder features of that level
    (for k >= 1) and the upsampled prediction of the coarser scale (once predictions
    start, as SfMLearner's DispNet), and predicts at scale k when k < num_scales.

    Args:
        bottleneck_channels: channels of the input at level 6 (encoder output, plus any
            tiled code).
        encoder_channels: the 6 encoder widths (skip channels).
        num_scales: number of output scales, 1..5 (scale s = 1/2^s of the input size).
        width_divisor: divide the decoder widths by this (the mask decoder uses 2: a
            soft per-pixel weight needs less capacity than depth).
        norm: normalisation of every layer (:data:`NORMS`).
    Forward:
        bottleneck (B, C, h6, w6), skips (encoder features of levels 1..5), out_size (H, W)
        -> list of ``num_scales`` logits (B, 1, ceil(H/2^s), ceil(W/2^s)), finest first.
        The logits are the output layers' raw values (no BN/ReLU); callers apply sigmoid.
    """

    def __init__(
        self,
        bottleneck_channels: int,
        encoder_channels: Sequence[int],
        num_scales: int = 4,
        width_divisor: int = 1,
        norm: Norm = "batch",
    ):
        super().__init__()
        encoder_channels = check_encoder_channels(encoder_channels)
        if not 1 <= num_scales <= ENCODER_LEVELS - 1:
            raise ValueError(f"SkipDecoder: num_scales must be in 1..{ENCODER_LEVELS - 1}, got {num_scales}")
        self.num_scales = num_scales
        # Decoder width at level k mirrors the encoder width one level up; level 0 halves level 1.
        widths = {k: max(encoder_channels[k - 1] // width_divisor, 4) for k in range(1, ENCODER_LEVELS)}
        widths[0] = max(encoder_channels[0] // (2 * width_divisor), 4)
        self.blocks = nn.ModuleDict()
        self.outputs = nn.ModuleDict()
        in_ch = bottleneck_channels
        for k in range(ENCODER_LEVELS - 1, -1, -1):
            skip = encoder_channels[k - 1] if k >= 1 else 0
            extra = 1 if k < num_scales - 1 else 0  # the coarser scale's prediction
            self.blocks[str(k)] = _UpBlock(in_ch, widths[k], skip, extra, norm)
            if k < num_scales:
                self.outputs[str(k)] = nn.Conv2d(widths[k], 1, 3, padding=1)
            in_ch = widths[k]

    def forward(
        self, bottleneck: torch.Tensor, skips: list[torch.Tensor], out_size: tuple[int, int]
    ) -> list[torch.Tensor]:
        if len(skips) < ENCODER_LEVELS - 1:
            raise ValueError(f"SkipDecoder: expected {ENCODER_LEVELS - 1} skip features, got {len(skips)}")
        x = bottleneck
        logits: dict[int, torch.Tensor] = {}
        for k in range(ENCODER_LEVELS - 1, -1, -1):
            size = tuple(skips[k - 1].shape[-2:]) if k >= 1 else tuple(out_size)
            extras = [skips[k - 1]] if k >= 1 else []
            if k + 1 in logits:
                extras.append(F.interpolate(torch.sigmoid(logits[k + 1]), size=size, mode="bilinear", align_corners=False))
            x = self.blocks[str(k)](x, size, extras)
            if k < self.num_scales:
                logits[k] = self.outputs[str(k)](x)
        return [logits[s] for s in range(self.num_scales)]
