"""Appearance loss of Sec. 3.6: L_ap = w_reg L_reg(M) + (1 - alpha) L_pho + alpha (1 - SSIM) / 2.

- ``L_pho``: mask-weighted L1 photometric error ``M |I_hat - I|`` (mean over colour
  channels), summed over valid pixels and divided by the number of valid pixels. The
  divisor is the valid count, not the mask sum, so lowering the mask lowers the loss and
  ``L_reg`` is what keeps it from collapsing (SfMLearner's formulation).
- SSIM term: the paper writes ``alpha SSIM/2`` but a loss to minimise must be the
  dissimilarity ``(1 - SSIM)/2`` in [0, 1]; it is weighted by the same mask and valid
  pixels as L_pho.
- ``L_reg``: SfMLearner's mask regulariser, the binary cross-entropy of the mask against
  1 (``-log M``), averaged over pixels.

Each term is computed per scale and averaged over the scales.
"""

from __future__ import annotations

import torch

from savo.losses.ssim import ssim

__all__ = [
    "photometric_l1",
    "ssim_dissimilarity",
    "mask_regularization",
    "appearance_loss",
]


def _check_pair(name: str, warped: torch.Tensor, target: torch.Tensor, valid: torch.Tensor, mask: torch.Tensor | None) -> None:
    if warped.dim() != 4 or warped.shape != target.shape:
        raise ValueError(f"{name}: warped and target must both be (N, C, H, W), got {tuple(warped.shape)} and {tuple(target.shape)}")
    n, _, h, w = warped.shape
    for label, t in (("valid", valid), ("mask", mask)):
        if t is not None and tuple(t.shape) != (n, 1, h, w):
            raise ValueError(f"{name}: {label} must have shape {(n, 1, h, w)}, got {tuple(t.shape)}")


def _weighted_mean(error: torch.Tensor, valid: torch.Tensor, mask: torch.Tensor | None) -> torch.Tensor:
    """error (N, 1, H, W) -> sum(mask * valid * error) / count(valid)."""
    weight = valid if mask is None else valid * mask.float()
    return (weight * error).sum() / valid.sum().clamp_min(1.0)


def photometric_l1(
    warped: torch.Tensor, target: torch.Tensor, valid: torch.Tensor, mask: torch.Tensor | None = None
) -> torch.Tensor:
    """Masked L1 error averaged over valid pixels. warped, target (N, C, H, W); valid, mask (N, 1, H, W)."""
    _check_pair("photometric_l1", warped, target, valid, mask)
    error = (warped.float() - target.float()).abs().mean(1, keepdim=True)
    return _weighted_mean(error, valid.float(), mask)


def ssim_dissimilarity(
    warped: torch.Tensor, target: torch.Tensor, valid: torch.Tensor, mask: torch.Tensor | None = None, window: int = 10
) -> torch.Tensor:
    """Masked (1 - SSIM)/2 averaged over valid pixels (same shapes as :func:`photometric_l1`)."""
    _check_pair("ssim_dissimilarity", warped, target, valid, mask)
    error = ((1.0 - ssim(warped, target, window)) / 2.0).mean(1, keepdim=True)
    return _weighted_mean(error, valid.float(), mask)


def mask_regularization(masks: list[torch.Tensor]) -> torch.Tensor:
    """Mean over scales of the BCE of each mask against 1 (``-log M`` per pixel)."""
    if not masks:
        raise ValueError("mask_regularization: no masks given")
    return torch.stack([-torch.log(m.float().clamp_min(1e-7)).mean() for m in masks]).mean()


def appearance_loss(
    warped: list[torch.Tensor],
    target: torch.Tensor,
    valid: list[torch.Tensor],
    masks: list[torch.Tensor] | None = None,
    alpha: float = 0.85,
    ssim_window: int = 10,
    mask_reg_weight: float = 0.2,
) -> dict[str, torch.Tensor]:
    """L_ap averaged over scales.

    Args:
        warped: per scale, (N, 3, H, W) source frames warped into the targets.
        target: (N, 3, H, W) target frames (the same at every scale: warps are full resolution).
        valid: per scale, (N, 1, H, W) 1 where the warp landed inside the source image.
        masks: per scale, (N, 1, h_s, w_s) explainability masks (upsampled bilinearly
            to H x W for the photometric terms), or None for mask = 1 and no L_reg.
        alpha: SSIM weight (0.85); ssim_window: SSIM window (10);
        mask_reg_weight: weight of L_reg.
    Returns:
        ``{"ap", "pho", "ssim", "mask_reg"}`` (scale averages; mask_reg is 0 without masks).
    """
    if len(warped) != len(valid) or not warped or (masks is not None and len(masks) != len(warped)):
        raise ValueError(
            f"appearance_loss: need one warped, valid (and mask) per scale, got {len(warped)}, {len(valid)}, "
            f"{None if masks is None else len(masks)}"
        )
    pho, dssim = [], []
    for s, (w_s, v_s) in enumerate(zip(warped, valid)):
        m_s = None
        if masks is not None:
            m_s = masks[s]
            if tuple(m_s.shape[-2:]) != tuple(target.shape[-2:]):
                m_s = torch.nn.functional.interpolate(m_s.float(), size=tuple(target.shape[-2:]), mode="bilinear", align_corners=False)
        pho.append(photometric_l1(w_s, target, v_s, m_s))
        dssim.append(ssim_dissimilarity(w_s, target, v_s, m_s, ssim_window))
    pho_t, ssim_t = torch.stack(pho).mean(), torch.stack(dssim).mean()
    reg = mask_regularization(masks) if masks is not None else pho_t.new_zeros(())
    ap = mask_reg_weight * reg + (1.0 - alpha) * pho_t + alpha * ssim_t
    return {"ap": ap, "pho": pho_t, "ssim": ssim_t, "mask_reg": reg}
