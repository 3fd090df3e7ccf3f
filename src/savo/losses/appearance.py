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

Each term is computed per scale (every scale's warp is at the input resolution,
:func:`savo.models.sequence_model.warp_frames`) and averaged over the scales.
"""

from __future__ import annotations

import torch

from savo.losses.ssim import ssim, ssim_many
from savo.utils.shapes import check_shape

__all__ = [
    "photometric_l1",
    "ssim_dissimilarity",
    "appearance_error_maps",
    "mask_regularization",
    "appearance_loss",
]


def _check_pair(name: str, warped: torch.Tensor, target: torch.Tensor, valid: torch.Tensor, mask: torch.Tensor | None) -> None:
    """warped and target (N, C, H, W) alike; valid and mask (N, 1, H, W) where given."""
    dims = check_shape("warped", warped, ("N", "C", "H", "W"), name)
    check_shape("target", target, ("N", "C", "H", "W"), name, dims, context=" like warped")
    for label, t in (("valid", valid), ("mask", mask)):
        if t is not None:
            check_shape(label, t, ("N", 1, "H", "W"), name, dims)


def _weighted_mean(error: torch.Tensor, valid: torch.Tensor, mask: torch.Tensor | None) -> torch.Tensor:
    """error (N, 1, H, W) -> sum(mask * valid * error) / count(valid)."""
    weight = valid if mask is None else valid * mask.float()
    return (weight * error).sum() / valid.sum().clamp_min(1.0)


def _l1_map(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Per-pixel L1 averaged over the colour channels: (N, C, H, W) twice -> (N, 1, H, W)."""
    return (a.float() - b.float()).abs().mean(1, keepdim=True)


def _dissimilarity(ssim_map: torch.Tensor) -> torch.Tensor:
    """(1 - SSIM)/2 averaged over the colour channels: (N, C, H, W) -> (N, 1, H, W)."""
    return ((1.0 - ssim_map) / 2.0).mean(1, keepdim=True)


def _dssim_map(a: torch.Tensor, b: torch.Tensor, window: int) -> torch.Tensor:
    """Per-pixel (1 - SSIM)/2 averaged over the colour channels: (N, C, H, W) twice -> (N, 1, H, W)."""
    return _dissimilarity(ssim(a, b, window))


def photometric_l1(
    warped: torch.Tensor, target: torch.Tensor, valid: torch.Tensor, mask: torch.Tensor | None = None
) -> torch.Tensor:
    """Masked L1 error averaged over valid pixels. warped, target (N, C, H, W); valid, mask (N, 1, H, W)."""
    _check_pair("photometric_l1", warped, target, valid, mask)
    return _weighted_mean(_l1_map(warped, target), valid.float(), mask)


def ssim_dissimilarity(
    warped: torch.Tensor, target: torch.Tensor, valid: torch.Tensor, mask: torch.Tensor | None = None, window: int = 10
) -> torch.Tensor:
    """Masked (1 - SSIM)/2 averaged over valid pixels (same shapes as :func:`photometric_l1`)."""
    _check_pair("ssim_dissimilarity", warped, target, valid, mask)
    return _weighted_mean(_dssim_map(warped, target, window), valid.float(), mask)


def _blend(l1: torch.Tensor, dssim: torch.Tensor, alpha: float) -> torch.Tensor:
    """The per-pixel appearance error (1 - alpha) L1 + alpha (1 - SSIM)/2."""
    return (1.0 - alpha) * l1 + alpha * dssim


def appearance_error_maps(
    candidates: list[torch.Tensor], target: torch.Tensor, alpha: float = 0.85, window: int = 10
) -> list[torch.Tensor]:
    """Per-pixel appearance error ``(1 - alpha) L1 + alpha (1 - SSIM)/2`` of each candidate.

    The error the training loss averages, before masks and valid pixels: what test-time
    refinement (:mod:`savo.infer.step_refine`) compares across candidate warps.

    Args:
        candidates: K tensors (N, C, H, W), images in [0, 1] (warped sources).
        target: (N, C, H, W) the target images.
        alpha: SSIM weight; window: SSIM window.
    Returns:
        K maps (N, 1, H, W), averaged over the colour channels.
    """
    dims = check_shape("target", target, ("N", "C", "H", "W"), "appearance_error_maps")
    for k, c in enumerate(candidates):
        check_shape(f"candidates[{k}]", c, ("N", "C", "H", "W"), "appearance_error_maps", dims, context=" (the target's shape)")
    ssims = ssim_many(candidates, target, window)
    return [_blend(_l1_map(c, target), _dissimilarity(m), alpha) for c, m in zip(candidates, ssims)]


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
        target: (N, 3, H, W) target frames (the same at every scale).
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
    for w_s, v_s in zip(warped, valid):
        _check_pair("appearance_loss", w_s, target, v_s, None)
    size = tuple(target.shape[-2:])
    # Every scale's warp against the target in one call (the target's statistics once).
    dssim_maps = [_dissimilarity(m) for m in ssim_many(list(warped), target, ssim_window)]
    pho, dssim = [], []
    for s, (w_s, v_s) in enumerate(zip(warped, valid)):
        m_s = None
        if masks is not None:
            m_s = masks[s]
            if tuple(m_s.shape[-2:]) != size:
                m_s = torch.nn.functional.interpolate(m_s.float(), size=size, mode="bilinear", align_corners=False)
        v_s = v_s.float()
        pho.append(_weighted_mean(_l1_map(w_s, target), v_s, m_s))
        dssim.append(_weighted_mean(dssim_maps[s], v_s, m_s))
    pho_t, ssim_t = torch.stack(pho).mean(), torch.stack(dssim).mean()
    reg = mask_regularization(masks) if masks is not None else pho_t.new_zeros(())
    ap = mask_reg_weight * reg + (1.0 - alpha) * pho_t + alpha * ssim_t
    return {"ap": ap, "pho": pho_t, "ssim": ssim_t, "mask_reg": reg}
