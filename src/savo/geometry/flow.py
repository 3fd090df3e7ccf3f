"""Chaining dense optical flows (pure, batched torch functions).

Flow convention (as :mod:`savo.data.flow`): ``F(a, b)`` is defined on the grid of image a,
``a[y, x] ~ b[y + F[1, y, x], x + F[0, y, x]]``; channel 0 is u (columns), channel 1 is v
(rows). The functions here take flows *normalised* by the image size, ``F / (W, H)``, as
the batches carry them.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from savo.geometry.precision import full_precision
from savo.utils.shapes import check_shape

__all__ = ["chain_flows", "invert_flow"]


@full_precision
def chain_flows(first: torch.Tensor, second: torch.Tensor) -> torch.Tensor:
    """``F(a, c)`` from ``F(a, b)`` and ``F(b, c)``: ``first(x) + second(x + first(x))``.

    Args:
        first: (B, 2, H, W) normalised flow F(a, b) on the grid of a.
        second: (B, 2, H, W) normalised flow F(b, c) on the grid of b.
    Returns:
        (B, 2, H, W) normalised flow F(a, c) on the grid of a. ``second`` is sampled
        bilinearly where ``first`` lands (clamped to the border outside the image).

    >>> f = torch.full((1, 2, 4, 6), 0.1)
    >>> torch.allclose(chain_flows(f, f), torch.full((1, 2, 4, 6), 0.2))
    True
    """
    check_shape("first", first, ("B", 2, "H", "W"), "chain_flows")
    check_shape("second", second, ("B", 2, "H", "W"), "chain_flows")
    if first.shape != second.shape:
        raise ValueError(f"chain_flows: flows differ in shape: {tuple(first.shape)} vs {tuple(second.shape)}")
    return first + _sample_at(second, first)


def _sample_at(flow: torch.Tensor, displacement: torch.Tensor) -> torch.Tensor:
    """``flow`` read bilinearly at ``x + displacement(x)`` (both normalised, (B, 2, H, W);
    clamped to the border outside the image)."""
    _, _, h, w = displacement.shape
    ys = torch.arange(h, dtype=displacement.dtype, device=displacement.device)
    xs = torch.arange(w, dtype=displacement.dtype, device=displacement.device)
    gy, gx = torch.meshgrid(ys, xs, indexing="ij")
    # Pixel centres of grid_sample(align_corners=False): x_norm = (2x + 1) / W - 1; a
    # normalised displacement d (a fraction of W) moves x_norm by 2 d.
    base = torch.stack([(2.0 * gx + 1.0) / w - 1.0, (2.0 * gy + 1.0) / h - 1.0], -1)
    grid = base.unsqueeze(0) + 2.0 * displacement.permute(0, 2, 3, 1)
    return F.grid_sample(flow, grid, mode="bilinear", padding_mode="border", align_corners=False)


@full_precision
def invert_flow(flow: torch.Tensor, iterations: int = 3) -> torch.Tensor:
    """``F(b, a)`` on the grid of b from ``F(a, b)`` on the grid of a, by the fixed point
    ``G(y) = -F(y + G(y))`` (``iterations`` rounds from ``G = -F``).

    A point of b that a does not show (disocclusion) gets the flow of its neighbourhood.

    Args:
        flow: (B, 2, H, W) normalised flow F(a, b) on the grid of a.
        iterations: fixed-point rounds (>= 1); 3 bring a smooth flow to well under 0.1 px.
    Returns:
        (B, 2, H, W) normalised flow F(b, a) on the grid of b.

    >>> f = torch.full((1, 2, 4, 6), 0.1)
    >>> torch.allclose(invert_flow(f), -f)
    True
    """
    check_shape("flow", flow, ("B", 2, "H", "W"), "invert_flow")
    if iterations < 1:
        raise ValueError(f"invert_flow: iterations must be >= 1, got {iterations}")
    inverse = -flow
    for _ in range(iterations):
        inverse = -_sample_at(flow, inverse)
    return inverse
