"""The ground plane in a depth map: a robust plane fit to the lower part of the image.

Used to give monocular outputs a metric scale from a known camera height
(``savo infer --camera-height H``): the camera's distance to the fitted plane is in the
depth's units, so ``H / height`` is the factor that makes depth and translations metres.

Frame conventions (those of :mod:`savo.geometry`): camera x right, y down, z forward; a
road below a camera looking ahead has its normal near ``+y`` (pointing from the camera
towards the road). A plane is ``{X : n . X = h}`` with a unit normal ``n`` oriented so
that ``n_y > 0``; ``h > 0`` is then the perpendicular distance from the camera centre
(the origin) down to the plane.

Method (:func:`fit_ground_plane`), per image of the batch:

1. the pixels of a window of the lower image (``rows`` and ``cols``, fractions of the
   height and width) with a finite, positive depth are back-projected with K;
2. RANSAC over ``hypotheses`` planes through 3 random points, keeping only planes whose
   normal is within ``max_tilt_deg`` of the camera's y axis and that pass below the
   camera; a point is an inlier when its distance to the plane is below
   ``inlier_threshold * h``. The threshold is relative to the height because a depth
   error of a fraction ``e`` moves a ground point by ``e * h`` off the plane, at any
   distance, so it does not depend on the (unknown) scale of the depth;
3. a total-least-squares refit (the normal is the smallest principal axis of the
   inliers) and a new inlier set, ``refine_iterations`` times.

Everything is batched and deterministic for a given ``seed``.

A flat road 1.5 below the camera (depth ``z = 1.5 fy / (v - cy)`` below the horizon, none
above): the fit finds the height and a normal along +y (down):

>>> import torch
>>> K = torch.tensor([[50.0, 0, 31.5], [0, 50.0, 19.5], [0, 0, 1]])
>>> v = torch.arange(40.0).view(40, 1).expand(40, 64)
>>> depth = torch.where(v > 19.5, 1.5 * 50 / (v - 19.5), torch.zeros(())).view(1, 1, 40, 64)
>>> fit = fit_ground_plane(depth, K[None])
>>> round(fit.height.item(), 4), [round(abs(n), 4) for n in fit.normal[0].tolist()], fit.valid.item()
(1.5, [0.0, 1.0, 0.0], True)
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from savo.geometry.camera import backproject
from savo.utils.shapes import check_shape

__all__ = ["GroundPlaneFit", "fit_ground_plane"]


@dataclass
class GroundPlaneFit:
    """Result of :func:`fit_ground_plane` for a batch of B depth maps (float64 tensors).

    Attributes:
        normal: (B, 3) unit normal, oriented towards the ground (``n_y > 0``); NaN where not valid.
        height: (B,) distance from the camera centre to the plane, in the depth's units; NaN
            where not valid.
        tilt_deg: (B,) angle between the normal and the camera's y axis (degrees).
        inlier_ratio: (B,) inliers / candidate points of the window (0 where not valid).
        residual: (B,) RMS point-to-plane distance of the inliers divided by ``height``.
        points: (B,) candidate points used (valid depth inside the window, after subsampling).
        valid: (B,) bool: a plane was found with at least ``min_points`` candidates and an
            inlier ratio of at least ``min_inlier_ratio``.
    """

    normal: torch.Tensor
    height: torch.Tensor
    tilt_deg: torch.Tensor
    inlier_ratio: torch.Tensor
    residual: torch.Tensor
    points: torch.Tensor
    valid: torch.Tensor

    def __len__(self) -> int:
        return int(self.height.shape[0])


def _window(fractions: tuple[float, float], size: int, name: str) -> tuple[int, int]:
    lo, hi = float(fractions[0]), float(fractions[1])
    if not (0.0 <= lo < hi <= 1.0):
        raise ValueError(f"fit_ground_plane: {name} must be fractions 0 <= start < end <= 1, got {fractions}")
    a, b = int(math.floor(lo * size)), int(math.ceil(hi * size))
    if b <= a:
        raise ValueError(f"fit_ground_plane: the {name} window {fractions} holds no pixel of {size}")
    return a, b


def _plane_through(tri: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(..., 3, 3) point triples -> unit normals (..., 3) with n_y >= 0, offsets (...,), ok (...,)."""
    e1 = tri[..., 1, :] - tri[..., 0, :]
    e2 = tri[..., 2, :] - tri[..., 0, :]
    n = torch.linalg.cross(e1, e2, dim=-1)
    norm = n.norm(dim=-1)
    # Nearly collinear triples (or repeated points) define no plane.
    ok = norm > 1e-9 * (e1.norm(dim=-1) * e2.norm(dim=-1)).clamp(min=1e-300)
    n = n / norm.clamp(min=1e-300)[..., None]
    n = torch.where(n[..., 1:2] < 0, -n, n)
    h = (n * tri[..., 0, :]).sum(-1)
    return n, h, ok


def fit_ground_plane(
    depth: torch.Tensor,
    K: torch.Tensor,
    *,
    rows: tuple[float, float] = (0.5, 1.0),
    cols: tuple[float, float] = (0.15, 0.85),
    max_tilt_deg: float = 20.0,
    inlier_threshold: float = 0.05,
    hypotheses: int = 128,
    max_points: int = 2048,
    refine_iterations: int = 3,
    min_points: int = 30,
    min_inlier_ratio: float = 0.2,
    mask: torch.Tensor | None = None,
    seed: int = 0,
) -> GroundPlaneFit:
    """Fit the ground plane below the camera in each depth map of a batch.

    Args:
        depth: (B, 1, H, W) z-depth (any units; <= 0 or non-finite = no depth).
        K: (B, 3, 3) intrinsics of the depth maps (pixel centres at integer coordinates).
        rows, cols: the window searched, as fractions ``(start, end)`` of the height (from the
            top) and the width; the default is the lower half, without the outer 15 % each side.
        max_tilt_deg: largest angle between the plane normal and the camera's y axis.
        inlier_threshold: inlier band, as a fraction of the plane's distance to the camera.
        hypotheses: RANSAC planes tried per image.
        max_points: candidates per image are subsampled to at most this many.
        refine_iterations: least-squares refits on the inliers after RANSAC.
        min_points, min_inlier_ratio: below these a fit is not ``valid``.
        mask: optional (B, 1, H, W) bool, False = ignore the pixel.
        seed: seed of the random sampling (the result is deterministic for a seed).
    Returns:
        :class:`GroundPlaneFit` (float64, on the device of ``depth``).
    """
    dims = check_shape("depth", depth, ("B", 1, "H", "W"), "fit_ground_plane")
    b, _, h_img, w_img = depth.shape
    check_shape("K", K, ("B", 3, 3), "fit_ground_plane", dims, context=" like the depth batch")
    if mask is not None:
        check_shape("mask", mask, ("B", 1, "H", "W"), "fit_ground_plane", dims, context=" like depth")
    if not (0.0 < max_tilt_deg <= 90.0):
        raise ValueError(f"fit_ground_plane: max_tilt_deg must be in (0, 90], got {max_tilt_deg}")
    if not (inlier_threshold > 0.0):
        raise ValueError(f"fit_ground_plane: inlier_threshold must be positive, got {inlier_threshold}")
    if hypotheses < 1 or max_points < 3 or refine_iterations < 0:
        raise ValueError(
            f"fit_ground_plane: need hypotheses >= 1, max_points >= 3, refine_iterations >= 0; got "
            f"{hypotheses}, {max_points}, {refine_iterations}"
        )
    r0, r1 = _window(rows, h_img, "rows")
    c0, c1 = _window(cols, w_img, "cols")
    device = depth.device
    f64 = torch.float64

    d = depth.detach().to(f64)
    ok_pix = torch.isfinite(d) & (d > 0)
    if mask is not None:
        ok_pix &= mask.to(torch.bool)
    pts = backproject(torch.where(ok_pix, d, torch.ones_like(d)), K.detach().to(f64))
    pts = pts[:, :, r0:r1, c0:c1].reshape(b, 3, -1).transpose(1, 2)  # (B, N, 3)
    ok = ok_pix[:, 0, r0:r1, c0:c1].reshape(b, -1) & torch.isfinite(pts).all(-1)
    n_all = pts.shape[1]

    # Random sampling on the CPU (one generator, same numbers on any device).
    gen = torch.Generator().manual_seed(int(seed))
    m = min(int(max_points), n_all)
    score = torch.rand(b, n_all, generator=gen, dtype=f64).to(device)
    score = torch.where(ok, score, torch.full_like(score, -1.0))
    idx = score.topk(m, dim=1).indices  # valid points first, in random order
    P = torch.gather(pts, 1, idx[..., None].expand(b, m, 3))  # (B, M, 3)
    valid_pt = torch.gather(ok, 1, idx)  # (B, M)
    count = valid_pt.sum(1)

    # RANSAC hypotheses: triples of valid candidates.
    weights = valid_pt.to(f64).cpu()
    weights[count.cpu() == 0] = 1.0
    triples = torch.multinomial(weights, 3 * int(hypotheses), replacement=True, generator=gen).to(device)
    tri = torch.gather(P, 1, triples[..., None].expand(b, 3 * int(hypotheses), 3)).reshape(b, int(hypotheses), 3, 3)
    n_h, h_h, ok_h = _plane_through(tri)  # (B, I, 3), (B, I), (B, I)
    cos_max = math.cos(math.radians(max_tilt_deg))
    ok_h &= (h_h > 0) & (n_h[..., 1] >= cos_max)
    residual = (torch.einsum("bmk,bik->bim", P, n_h) - h_h[..., None]).abs()  # (B, I, M)
    inl = (residual < inlier_threshold * h_h[..., None]) & valid_pt[:, None, :]
    votes = torch.where(ok_h, inl.sum(-1), torch.full_like(h_h, -1, dtype=torch.long))
    best = votes.argmax(1)
    found = votes.gather(1, best[:, None])[:, 0] > 0
    normal = n_h.gather(1, best[:, None, None].expand(b, 1, 3))[:, 0]
    height = h_h.gather(1, best[:, None])[:, 0]

    def inliers_of(n: torch.Tensor, h: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        r = ((P * n[:, None, :]).sum(-1) - h[:, None]).abs()
        return (r < inlier_threshold * h.clamp(min=0)[:, None]) & valid_pt, r

    for _ in range(int(refine_iterations)):
        inl_b, _ = inliers_of(normal, height)
        w = inl_b.to(f64)
        cnt = w.sum(1)
        c = (w[..., None] * P).sum(1) / cnt.clamp(min=1.0)[:, None]
        X = (P - c[:, None, :]) * w[..., None]
        cov = X.transpose(1, 2) @ (P - c[:, None, :]) / cnt.clamp(min=1.0)[:, None, None]
        _, vecs = torch.linalg.eigh(cov)
        n_new = vecs[..., 0]
        n_new = torch.where(n_new[:, 1:2] < 0, -n_new, n_new)
        h_new = (n_new * c).sum(-1)
        take = found & (cnt >= 3) & (h_new > 0) & (n_new[:, 1] >= cos_max) & torch.isfinite(h_new)
        normal = torch.where(take[:, None], n_new, normal)
        height = torch.where(take, h_new, height)

    inl_b, r = inliers_of(normal, height)
    n_in = inl_b.sum(1)
    ratio = n_in.to(f64) / count.clamp(min=1).to(f64)
    rms = torch.sqrt((r.pow(2) * inl_b).sum(1) / n_in.clamp(min=1)) / height.clamp(min=1e-300)
    valid = found & (count >= int(min_points)) & (ratio >= float(min_inlier_ratio))
    nan = torch.full_like(height, float("nan"))
    tilt = torch.rad2deg(torch.acos(normal[:, 1].clamp(-1.0, 1.0)))
    return GroundPlaneFit(
        normal=torch.where(valid[:, None], normal, nan[:, None].expand(b, 3)),
        height=torch.where(valid, height, nan),
        tilt_deg=torch.where(valid, tilt, nan),
        inlier_ratio=torch.where(valid, ratio, torch.zeros_like(ratio)),
        residual=torch.where(valid, rms, nan),
        points=count,
        valid=valid,
    )
