"""PoseMaskNet P of Sec. 3.4: T_{a}_{b} = P((I_a, D_a), (I_b, D_b)), plus the explainability mask.

Input: two RGBD images stacked into 8 channels ``[I_a, d_a, I_b, d_b]`` (10 with
``use_flow``: the pair's optical flow F(I_a, I_b), normalised as the flow encoder's
input, appended; see docs/deviations.md). The depth
channels are disparities ``1/D`` divided by the mean disparity of the pair: disparity is
bounded (far points -> 0, no blow-up at 100 m), and dividing both maps by one joint mean
removes the arbitrary global scale of monocular depth while keeping the relative scale
between the two frames.

The 6-layer stride-2 encoder is followed (when the model's pose uses codes) by the two
refined codes (c'_a, c'_b) tiled and concatenated at the bottleneck, a 3x3 Conv-BN-ReLU,
global average pooling and two fully connected output layers: Euler angles and
translation, scaled by ``pose_scale`` (0.01 as SfMLearner) so initial motions are small.

Convention: with frame a = t-1 and frame b = t the output is the pose vector
``[rx, ry, rz, tx, ty, tz]`` of ``T_{t-1}_t`` (maps points of frame t into frame t-1),
so frame a is the source and frame b the target of view synthesis; the mask is for the
target frame b.

The mask decoder (only when built with ``use_mask``) has skip connections to the pose
encoder, half the widths of DepthNet's decoder, and gives sigmoid masks at
``num_scales`` scales.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn

from savo.models.depth_net import IMAGE_MEAN, IMAGE_STD
from savo.models.flow_encoder import FLOW_INPUT_GAIN
from savo.models.layers import ConvEncoder, Norm, SkipDecoder, conv_norm_relu, tile_code
from savo.utils.shapes import check_shape

__all__ = ["PoseMaskNet", "normalised_disparity_pair"]


def normalised_disparity_pair(depth_a: torch.Tensor, depth_b: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Depths (B, 1, H, W) -> disparities 1/D divided by the joint mean disparity of each pair."""
    disp_a, disp_b = 1.0 / depth_a.clamp_min(1e-6), 1.0 / depth_b.clamp_min(1e-6)
    mean = 0.5 * (disp_a.mean(dim=(1, 2, 3), keepdim=True) + disp_b.mean(dim=(1, 2, 3), keepdim=True))
    return disp_a / mean, disp_b / mean


class PoseMaskNet(nn.Module):
    """Relative pose (and explainability mask) from two RGBD frames.

    Args:
        channels: the 6 encoder widths.
        code_dim: size of the refined codes fed at the bottleneck, or None (no code input).
        use_mask: build the mask decoder.
        num_scales: mask scales.
        pose_scale: multiplier of the raw pose outputs.
        rotation_gain: extra multiplier of the rotation outputs (their scale is
            ``pose_scale * rotation_gain``); 1 = one scale for both.
        norm: normalisation of the encoder, the pose conv and the mask decoder
            (``batch``, ``group`` or ``none``; :data:`savo.models.layers.NORMS`).
        use_flow: the pair's flow is 2 more input channels.
    """

    def __init__(
        self,
        channels: Sequence[int],
        code_dim: int | None = 128,
        use_mask: bool = True,
        num_scales: int = 4,
        pose_scale: float = 0.01,
        norm: Norm = "batch",
        rotation_gain: float = 1.0,
        use_flow: bool = False,
    ):
        super().__init__()
        self.code_dim = code_dim
        self.use_mask = use_mask
        self.num_scales = num_scales
        self.pose_scale = pose_scale
        self.rotation_gain = rotation_gain
        self.use_flow = use_flow
        self.encoder = ConvEncoder(10 if use_flow else 8, channels, norm=norm)
        top = self.encoder.channels[-1]
        self.pose_conv = conv_norm_relu(top + 2 * (code_dim or 0), top, 3, norm=norm)
        self.rotation = nn.Linear(top, 3)
        self.translation = nn.Linear(top, 3)
        if rotation_gain != 1.0:
            # The gain speeds up how fast the rotation learns, not where it starts: the
            # initial outputs are those of gain 1 (otherwise a gain of 5 starts every pair
            # at up to ~1 degree of random rotation).
            with torch.no_grad():
                self.rotation.weight.div_(rotation_gain)
                self.rotation.bias.div_(rotation_gain)
        self.mask_decoder = (
            SkipDecoder(top, self.encoder.channels, num_scales, width_divisor=2, norm=norm) if use_mask else None
        )

    def _check(self, name: str, x: torch.Tensor, channels: int, dims: dict[str, int] | None = None) -> dict[str, int]:
        """x is (B, channels, H, W), with the B, H and W bound in ``dims`` (those of img_a)."""
        return check_shape(name, x, ("B", channels, "H", "W"), "PoseMaskNet", dims, context=" like img_a" if dims else "")

    def forward(
        self,
        img_a: torch.Tensor,
        depth_a: torch.Tensor,
        img_b: torch.Tensor,
        depth_b: torch.Tensor,
        code_a: torch.Tensor | None = None,
        code_b: torch.Tensor | None = None,
        with_mask: bool = True,
        mask_items: int | None = None,
        flow: torch.Tensor | None = None,
    ) -> tuple[torch.Tensor, list[torch.Tensor] | None]:
        """(img_a, depth_a) = source frame t-1, (img_b, depth_b) = target frame t.

        Args:
            img_a, img_b: (B, 3, H, W) images in [0, 1].
            depth_a, depth_b: (B, 1, H, W) depths.
            code_a, code_b: (B, D) refined codes (required iff built with ``code_dim``).
            with_mask: also decode the mask (ignored when built without a mask decoder).
            mask_items: decode masks only for the first ``mask_items`` batch items (the
                sequence model batches consecutive pairs, which need masks, with the
                long-span pairs of the trajectory-consistency loss, which do not).
            flow: (B, 2, H, W) normalised flow F(I_a, I_b) (required iff built with ``use_flow``).
        Returns:
            pose_vec (B, 6) of ``T_a_b``; masks: list of num_scales (n, 1, H/2^s, W/2^s)
            sigmoid maps for frame b (n = mask_items or B), or None.
        """
        dims = self._check("img_a", img_a, 3)
        self._check("depth_a", depth_a, 1, dims)
        self._check("img_b", img_b, 3, dims)
        self._check("depth_b", depth_b, 1, dims)
        if (code_a is None or code_b is None) != (self.code_dim is None):
            raise ValueError(
                "PoseMaskNet: "
                + ("this net takes code_a and code_b" if self.code_dim is not None else "this net was built without codes")
            )
        if (flow is None) == self.use_flow:
            raise ValueError("PoseMaskNet: " + ("this net takes the pair's flow" if self.use_flow else "this net was built without flow"))
        disp_a, disp_b = normalised_disparity_pair(depth_a, depth_b)
        parts = [(img_a - IMAGE_MEAN) / IMAGE_STD, disp_a.to(img_a.dtype), (img_b - IMAGE_MEAN) / IMAGE_STD, disp_b.to(img_a.dtype)]
        if flow is not None:
            self._check("flow", flow, 2, dims)
            parts.append(FLOW_INPUT_GAIN * flow.to(img_a.dtype))
        x = torch.cat(parts, 1)
        features = self.encoder(x)
        bottleneck = features[-1]
        pose_in = bottleneck
        if self.code_dim is not None:
            for name, code in (("code_a", code_a), ("code_b", code_b)):
                check_shape(name, code, ("B", self.code_dim), "PoseMaskNet", dims)
            h, w = bottleneck.shape[-2:]
            pose_in = torch.cat(
                [bottleneck, tile_code(code_a.to(bottleneck.dtype), h, w), tile_code(code_b.to(bottleneck.dtype), h, w)], 1
            )
        pooled = self.pose_conv(pose_in).mean(dim=(2, 3))
        # The pose heads run in float32 even under autocast: poses are small numbers whose
        # differences (trajectory consistency) and products (trajectories) need the digits.
        with torch.autocast(device_type=pooled.device.type, enabled=False):
            pooled = pooled.float()
            rotation = self.rotation_gain * self.rotation(pooled)
            pose_vec = self.pose_scale * torch.cat([rotation, self.translation(pooled)], -1)

        masks = None
        if with_mask and self.mask_decoder is not None:
            n = img_a.shape[0] if mask_items is None else mask_items
            if not 0 < n <= img_a.shape[0]:
                raise ValueError(f"PoseMaskNet: mask_items must be in 1..{img_a.shape[0]}, got {mask_items}")
            logits = self.mask_decoder(bottleneck[:n], [f[:n] for f in features[:-1]], tuple(img_a.shape[-2:]))
            masks = [torch.sigmoid(logit.float()) for logit in logits]
        return pose_vec, masks
