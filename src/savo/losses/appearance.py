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

Each term is computed per scale and averaged over the scales. A scale whose warp is
smaller than the target (``loss.warp_resolution=native``: each scale warped at its own
size) is compared with the target (and the sources) area-downsampled to its size, and its
SSIM window covers the same part of the image as the full-resolution one
(:func:`scaled_window`, at least 3 pixels).

Auto-masking (``sources`` given; ``loss.automask``, monodepth2's): a pixel whose
*unwarped* source already matches the target better than the warped one (a camera that
stands still, an object moving with it, a texture-less area) is not evidence about depth
or motion. Its per-pixel error is replaced by the identity error (a constant for the
networks), so it adds no gradient and cannot be exploited: warping worse never lowers
the loss below the identity error. Without it, frames in which the camera stops teach
the depth net to put the centre of the image at infinity (the only depth that makes a
non-zero predicted translation reproduce an unchanged image).
"""

from __future__ import annotations

import torch

from savo.losses.ssim import ssim, ssim_many
from savo.utils.shapes import check_shape

__all__ = [
    "scaled_window",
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


def scaled_window(window: int, full_width: int, width: int) -> int:
    """The SSIM window at an image ``width`` that covers what ``window`` covers at ``full_width``.

    >>> [scaled_window(10, 192, w) for w in (192, 96, 48, 24)]
    [10, 5, 3, 3]
    """
    if width == full_width:
        return window
    return max(min(3, window), round(window * width / full_width))


def _downsampled(x: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
    """(N, C, H, W) -> (N, C, *size), area-averaged (the identity at the same size)."""
    if tuple(x.shape[-2:]) == tuple(size):
        return x
    return torch.nn.functional.interpolate(x.float(), size=tuple(size), mode="area")


#: Margin by which the identity error must beat the warp's to mask a pixel.
AUTOMASK_TIE = 1e-5


def _pixel_errors(a: torch.Tensor, b: torch.Tensor, window: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Per-pixel (L1, (1 - SSIM)/2), each averaged over the colour channels: (N, 1, H, W) twice."""
    return _l1_map(a, b), _dssim_map(a, b, window)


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


def _smaller(
    first: tuple[torch.Tensor, torch.Tensor],
    second: tuple[torch.Tensor, torch.Tensor],
    alpha: float,
    valid: tuple[torch.Tensor, torch.Tensor] | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Per pixel, the (L1, (1 - SSIM)/2) pair of the source with the smaller blended error
    (ties: the first); with ``valid`` (the two sources' (N, 1, H, W) maps), only a source that
    landed can be chosen, and the second wherever the first did not land. The choice carries
    no gradient."""
    with torch.no_grad():
        pick = _blend(*second, alpha) < _blend(*first, alpha)
        if valid is not None:
            pick = (valid[1] > 0) & ((valid[0] <= 0) | pick)
    return torch.where(pick, second[0], first[0]), torch.where(pick, second[1], first[1])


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
    sources: torch.Tensor | None = None,
    alternatives: tuple[list[torch.Tensor], list[torch.Tensor], torch.Tensor | None] | None = None,
) -> dict[str, torch.Tensor]:
    """L_ap averaged over scales.

    Args:
        warped: per scale, (N, 3, H, W) source frames warped into the targets, or
            (N, 3, H_s, W_s) for a scale warped at its own size (module docstring).
        target: (N, 3, H, W) target frames (the same at every scale).
        valid: per scale, (N, 1, H, W) (or H_s x W_s) 1 where the warp landed inside the source image.
        masks: per scale, (N, 1, h_s, w_s) explainability masks (upsampled bilinearly
            to H x W for the photometric terms), or None for mask = 1 and no L_reg.
        alpha: SSIM weight (0.85); ssim_window: SSIM window (10);
        mask_reg_weight: weight of L_reg.
        sources: (N, 3, H, W) the unwarped source frames: turns on auto-masking (module
            docstring); None for none.
        alternatives: (warped, valid, sources) of a second source per target, shaped as
            ``warped``, ``valid`` and ``sources`` (``sources`` needed only with auto-masking;
            ``valid`` 0 where a target has no second source): per-pixel minimum over the two
            (module docstring). None: one source per target.
    Returns:
        ``{"ap", "pho", "ssim", "mask_reg", "automask"}`` (scale averages; mask_reg is 0
        without masks; ``automask`` is the fraction of valid pixels the warp explains
        better than the identity, 1 without auto-masking).
    """
    if len(warped) != len(valid) or not warped or (masks is not None and len(masks) != len(warped)):
        raise ValueError(
            f"appearance_loss: need one warped, valid (and mask) per scale, got {len(warped)}, {len(valid)}, "
            f"{None if masks is None else len(masks)}"
        )
    if sources is not None:
        check_shape("sources", sources, tuple(target.shape), "appearance_loss", context=" (the target's shape)")
    alt_warped: list[torch.Tensor] = []
    alt_valid: list[torch.Tensor] = []
    if alternatives is not None:
        alt_warped, alt_valid, alt_sources = alternatives
        if len(alt_warped) != len(warped) or len(alt_valid) != len(warped):
            raise ValueError(f"appearance_loss: need one alternative warped and valid per scale, got {len(alt_warped)}, {len(alt_valid)}")
        for a_w, a_v, w_s in zip(alt_warped, alt_valid, warped):
            check_shape("alternative warped", a_w, tuple(w_s.shape), "appearance_loss", context=" (the warped image's shape)")
            check_shape("alternative valid", a_v, (w_s.shape[0], 1) + tuple(w_s.shape[-2:]), "appearance_loss")
        if sources is not None:
            if alt_sources is None:
                raise ValueError("appearance_loss: auto-masking with alternatives needs the alternatives' sources")
            check_shape("alternative sources", alt_sources, tuple(target.shape), "appearance_loss", context=" (the target's shape)")
    full_hw = tuple(target.shape[-2:])
    sizes = [tuple(w_s.shape[-2:]) for w_s in warped]
    targets = {size: _downsampled(target, size) for size in dict.fromkeys(sizes)}
    windows = {size: scaled_window(ssim_window, full_hw[1], size[1]) for size in targets}
    for w_s, v_s in zip(warped, valid):
        _check_pair("appearance_loss", w_s, targets[tuple(w_s.shape[-2:])], v_s, None)
    identities = {}
    if sources is not None:
        with torch.no_grad():
            for size, target_s in targets.items():
                id_l1, id_dssim = _pixel_errors(_downsampled(sources, size), target_s, windows[size])
                if alternatives is not None:
                    alt_identity = _pixel_errors(_downsampled(alt_sources, size), target_s, windows[size])
                    id_l1, id_dssim = _smaller((id_l1, id_dssim), alt_identity, alpha)
                identities[size] = (id_l1, id_dssim, _blend(id_l1, id_dssim, alpha))
    # The warps of one size against their target in one call (the target's statistics once).
    n_scales = len(warped)
    candidates = list(warped) + list(alt_warped)
    dssim_maps: list[torch.Tensor | None] = [None] * len(candidates)
    for size, target_s in targets.items():
        group = [s for s, c in enumerate(candidates) if tuple(c.shape[-2:]) == size]
        for s, m in zip(group, ssim_many([candidates[s] for s in group], target_s, windows[size])):
            dssim_maps[s] = _dissimilarity(m)
    pho, dssim, kept = [], [], []
    for s, (w_s, v_s) in enumerate(zip(warped, valid)):
        size = sizes[s]
        m_s = None
        if masks is not None:
            m_s = masks[s]
            if tuple(m_s.shape[-2:]) != size:
                m_s = torch.nn.functional.interpolate(m_s.float(), size=size, mode="bilinear", align_corners=False)
        l1, ds = _l1_map(w_s, targets[size]), dssim_maps[s]
        v_s = v_s.float()
        if alternatives is not None:
            a_v = alt_valid[s].float()
            l1, ds = _smaller((l1, ds), (_l1_map(alt_warped[s], targets[size]), dssim_maps[n_scales + s]), alpha, (v_s, a_v))
            v_s = torch.maximum(v_s, a_v)
        if sources is not None:
            id_l1, id_dssim, id_err = identities[size]
            # Ties go to the warp (monodepth2 adds 1e-5 noise to the identity error for the
            # same reason): at initialisation the predicted motion is ~0, the warp equals
            # the source, and masking ties would leave no gradient to leave zero motion.
            use = _blend(l1.detach(), ds.detach(), alpha) <= id_err + AUTOMASK_TIE
            l1, ds = torch.where(use, l1, id_l1), torch.where(use, ds, id_dssim)
            kept.append((use.float() * v_s).sum() / v_s.sum().clamp_min(1.0))
        pho.append(_weighted_mean(l1, v_s, m_s))
        dssim.append(_weighted_mean(ds, v_s, m_s))
    pho_t, ssim_t = torch.stack(pho).mean(), torch.stack(dssim).mean()
    reg = mask_regularization(masks) if masks is not None else pho_t.new_zeros(())
    ap = mask_reg_weight * reg + (1.0 - alpha) * pho_t + alpha * ssim_t
    automask = torch.stack(kept).mean() if kept else pho_t.new_ones(())
    return {"ap": ap, "pho": pho_t, "ssim": ssim_t, "mask_reg": reg, "automask": automask.detach()}
