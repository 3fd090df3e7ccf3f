"""Test-time refinement of each step's length by the photometric error (not in the paper).

A monocular pose network regresses every step from one pair of frames, and the length of
its translation jitters from frame to frame by a few per cent (the translation's scale is
weakly seen by the network at 64x192), while the photometric error of the warp, with the
network's own depth, has a clear minimum in that length: at 64x192, averaged over a
sequence, it rises by 12-50 % for steps 20 % too long or too short (the trained demo
models of ``docs/deviations.md``, "Twenty-sixth round").
So each step's translation ``t`` is multiplied by the factor ``f`` in ``[1 - span, 1 + span]``
that minimises the training's appearance error

    E(f) = mean_p [(1 - alpha) |I_t - I_{t-1}<w_f>| + alpha (1 - SSIM) / 2],

where ``I_{t-1}<w_f>`` is the previous frame warped into the current one with the current
frame's depth and ``(R, f t)``, over the pixels that every candidate warp lands inside the
previous frame (so all candidates are judged on the same pixels). ``E`` is evaluated on a
grid of ``points`` factors and the minimum located by a parabola through the best grid
point and its neighbours. The rotation and the translation's direction are left as the
network gave them: the photometric error is nearly flat along the direction (a sideways
lean trades against a yaw), and refining it made the snippet ATE worse in that round.

No ground truth and no training: only the two frames, the network's depth and pose, and
the intrinsics. A step that does not move (a flat ``E``) keeps its length; a minimum at an
end of the grid is taken there (the error still falls beyond it: the nearest allowed length).

Where it helps: on the synthetic world, whose depth the demo's models learn well (abs_rel
about 0.2), it lowered the snippet ATE in 7 of 8 held-out sequences of four worlds. On the
real KITTI frames of ``../shared/data``, with the shipped weights and after ``savo adapt``,
the error's minimum lies beyond ±20 % for most steps (the depth there is poorer), and the
snippet ATE was worse on 2 of the 4 sequence-model pairs, level on 1 and better on 1. So the
engine runs it only when asked (``savo infer --refine``, ``Odometry(refine_steps=True)``).

Frames (as :func:`savo.geometry.inverse_warp`): ``T_source_target`` maps points of the
target (current) camera into the source (previous) camera; for a consecutive pair that is
``T_{t-1}_t``, the pose network's output.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from savo.geometry import inverse_warp, resize_intrinsics
from savo.losses.appearance import appearance_error_maps
from savo.utils.shapes import check_shape

__all__ = ["REFINE_SPAN", "REFINE_POINTS", "REFINE_MAX_PIXELS", "StepLengthFit", "refine_step_length"]

#: Largest relative change of a step's length the refinement may make.
REFINE_SPAN = 0.2
#: Factors evaluated between ``1 - span`` and ``1 + span`` (odd: 1 is on the grid).
REFINE_POINTS = 9
#: Larger frames are halved (area averaging) until they have at most this many pixels: the
#: cost stays that of a 64x192 frame (about 12 ms on one core of the project's CPU) at the
#: paper's 128x416, where a length error shows over twice as many pixels of motion.
REFINE_MAX_PIXELS = 16384
#: Below this relative spread of the errors over the grid, ``E`` is flat: the step keeps its length.
FLAT_ERROR = 1e-4


@dataclass
class StepLengthFit:
    """Result of :func:`refine_step_length`.

    factor: (B,) float32, the length multiplier of each step (1 where nothing was refined).
    grid: (points,) float32, the factors evaluated.
    errors: (B, points) float32, the appearance error at each grid factor (NaN where no
        pixel was valid).
    refined: (B,) bool, whether the step's length was changed.
    """

    factor: torch.Tensor
    grid: torch.Tensor
    errors: torch.Tensor
    refined: torch.Tensor


def _parabola_minimum(grid: torch.Tensor, errors: torch.Tensor) -> torch.Tensor:
    """(B,) the minimum of a parabola through each row's best grid point and its two neighbours;
    the grid point itself at an end of the grid or where the three are not convex."""
    best = errors.argmin(1)
    inner = best.clamp(1, grid.numel() - 2)
    rows = torch.arange(errors.shape[0])
    e_prev, e_mid, e_next = errors[rows, inner - 1], errors[rows, inner], errors[rows, inner + 1]
    curvature = e_prev - 2.0 * e_mid + e_next
    step = grid[1] - grid[0]
    offset = torch.where(curvature > 0, 0.5 * (e_prev - e_next) / curvature.clamp_min(1e-12), torch.zeros_like(curvature))
    at_end = (best == 0) | (best == grid.numel() - 1)
    return torch.where(at_end, grid[best], grid[inner] + offset.clamp(-1.0, 1.0) * step)


def refine_step_length(
    source: torch.Tensor,
    target: torch.Tensor,
    depth_target: torch.Tensor,
    T_source_target: torch.Tensor,
    K: torch.Tensor,
    *,
    alpha: float = 0.85,
    window: int = 10,
    span: float = REFINE_SPAN,
    points: int = REFINE_POINTS,
    grey: bool = True,
    max_pixels: int | None = REFINE_MAX_PIXELS,
) -> StepLengthFit:
    """The factor on each step's translation that minimises the photometric error of its warp.

    Args:
        source: (B, 3, H, W) previous frames in [0, 1].
        target: (B, 3, H, W) current frames in [0, 1].
        depth_target: (B, 1, H, W) the current frames' predicted depth, in the units of the
            translation.
        T_source_target: (B, 4, 4) the predicted steps (points of the current camera into
            the previous one).
        K: (B, 3, 3) intrinsics at H x W.
        alpha, window: SSIM weight and window of the appearance error (the training's,
            ``loss.alpha_ssim`` and ``loss.ssim_window``).
        span: the factor is searched in ``[1 - span, 1 + span]`` (0 < span < 1).
        points: grid points over that range (odd, at least 3).
        grey: compare the frames' grey versions (the mean of their channels): the same
            factors as the three channels to within a few tenths of a per cent on the demo's
            models, at 40 % of the cost; False: the colour channels, as the training loss.
        max_pixels: frames larger than this are compared at half size (repeatedly), with K
            resized to it (:data:`REFINE_MAX_PIXELS`); None: at full size.
    Returns:
        :class:`StepLengthFit`; multiply ``T_source_target[:, :3, 3]`` by ``factor``.
    Raises:
        ValueError: on inconsistent shapes or a bad span / number of points.
    """
    dims = check_shape("source", source, ("B", 3, "H", "W"), "refine_step_length")
    check_shape("target", target, ("B", 3, "H", "W"), "refine_step_length", dims)
    check_shape("depth_target", depth_target, ("B", 1, "H", "W"), "refine_step_length", dims)
    check_shape("T_source_target", T_source_target, ("B", 4, 4), "refine_step_length", dims)
    check_shape("K", K, ("B", 3, 3), "refine_step_length", dims)
    if not 0.0 < span < 1.0:
        raise ValueError(f"refine_step_length: span must be in (0, 1), got {span}")
    if points < 3 or points % 2 == 0:
        raise ValueError(f"refine_step_length: points must be odd and at least 3, got {points}")
    b, n = source.shape[0], int(points)
    grid = torch.linspace(1.0 - span, 1.0 + span, n, device=source.device)
    with torch.no_grad():
        if grey:
            source, target = source.float().mean(1, keepdim=True), target.float().mean(1, keepdim=True)
        h, w = source.shape[-2:]
        size = (h, w)
        while max_pixels is not None and size[0] * size[1] > max_pixels and min(size) >= 2 * max(window, 4):
            size = (size[0] // 2, size[1] // 2)
        if size != (h, w):
            source, target, depth_target = (
                torch.nn.functional.interpolate(x.float(), size=size, mode="area") for x in (source, target, depth_target)
            )
            K = resize_intrinsics(K.float(), (h, w), size)
        T = T_source_target.float()
        candidates = T.unsqueeze(1).repeat(1, n, 1, 1)  # (B, n, 4, 4)
        candidates[:, :, :3, 3] = candidates[:, :, :3, 3] * grid.view(1, n, 1)

        def per_candidate(x: torch.Tensor) -> torch.Tensor:  # (B, ...) -> (n*B, ...), candidate-major
            return x.float().unsqueeze(0).expand(n, *x.shape).reshape(n * b, *x.shape[1:])

        warped, valid = inverse_warp(
            per_candidate(source), per_candidate(depth_target), candidates.transpose(0, 1).reshape(n * b, 4, 4), per_candidate(K)
        )
        maps = appearance_error_maps(list(warped.split(b)), target.float(), alpha, window)
        common = valid.view(n, b, 1, *valid.shape[-2:]).prod(0)  # pixels every candidate lands on
        count = common.sum((1, 2, 3))
        errors = torch.stack([(m * common).sum((1, 2, 3)) for m in maps], 1) / count.clamp_min(1.0).unsqueeze(1)
        low, high = errors.min(1).values, errors.max(1).values
        ok = (count > 0) & torch.isfinite(errors).all(1) & (high - low > FLAT_ERROR * low.abs().clamp_min(1e-12))
        factor = torch.where(ok, _parabola_minimum(grid, torch.nan_to_num(errors, nan=0.0)), torch.ones(b, device=grid.device))
        errors = torch.where((count > 0).unsqueeze(1), errors, torch.full_like(errors, float("nan")))
    return StepLengthFit(factor=factor, grid=grid, errors=errors, refined=ok)
