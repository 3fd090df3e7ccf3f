"""Edge-aware smoothness: zero for constant disparity, edges allowed where the image has edges."""

from __future__ import annotations

import torch

from savo.losses import edge_aware_smoothness, multiscale_smoothness


def test_constant_disparity_is_perfectly_smooth():
    image = torch.rand(2, 3, 16, 24)
    assert edge_aware_smoothness(torch.full((2, 1, 16, 24), 0.3), image) == 0
    maps = [torch.full((2, 1, 16 // 2**s, 24 // 2**s), 3.0) for s in range(4)]
    assert multiscale_smoothness(maps, image) == 0


def test_depth_edges_cost_less_on_image_edges():
    disp = torch.ones(1, 1, 16, 16)
    disp[..., 8:] = 2.0  # a vertical disparity edge
    flat = torch.full((1, 3, 16, 16), 0.5)
    edged = flat.clone()
    edged[..., 8:] = 1.0  # the same edge in the image
    assert edge_aware_smoothness(disp, edged) < edge_aware_smoothness(disp, flat)


def test_normalised_smoothness_ignores_the_global_disparity_scale():
    torch.manual_seed(0)
    disp, image = torch.rand(1, 1, 16, 16) + 0.5, torch.rand(1, 3, 16, 16)
    assert torch.isclose(edge_aware_smoothness(disp, image), edge_aware_smoothness(0.1 * disp, image))
    assert edge_aware_smoothness(0.1 * disp, image, normalise=False) < edge_aware_smoothness(disp, image, normalise=False)


def test_scales_are_weighted_by_inverse_powers_of_two():
    torch.manual_seed(0)
    image = torch.rand(1, 3, 16, 16)
    d0, d1 = torch.rand(1, 1, 16, 16) + 0.5, torch.rand(1, 1, 8, 8) + 0.5
    small = torch.nn.functional.interpolate(image, size=(8, 8), mode="area")
    expected = edge_aware_smoothness(d0, image) + edge_aware_smoothness(d1, small) / 2
    assert torch.isclose(multiscale_smoothness([d0, d1], image), expected)
