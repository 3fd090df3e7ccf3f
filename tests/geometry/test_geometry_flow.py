"""chain_flows: F(a, c) from F(a, b) and F(b, c); invert_flow: F(b, a) from F(a, b); in normalised units."""

from __future__ import annotations

import pytest
import torch

from savo.geometry import chain_flows, invert_flow


def test_uniform_flows_add():
    a = torch.full((2, 2, 8, 12), 0.05)
    b = torch.full((2, 2, 8, 12), -0.02)
    torch.testing.assert_close(chain_flows(a, b), torch.full_like(a, 0.03))


def test_second_flow_is_read_where_the_first_lands():
    # F(b, c) grows linearly along x: its value where F(a, b) lands is read, not where it starts.
    h, w = 6, 40
    xs = (torch.arange(w, dtype=torch.float64) + 0.5) / w  # pixel centres as fractions of W
    second = torch.zeros(1, 2, h, w, dtype=torch.float64)
    second[0, 0] = 0.1 * xs  # u of F(b, c)
    shift_px = 3
    first = torch.zeros_like(second)
    first[0, 0] = shift_px / w
    out = chain_flows(first, second)
    inside = slice(0, w - shift_px)  # the landing point stays inside the image
    expected = shift_px / w + 0.1 * (xs[inside] + shift_px / w)
    torch.testing.assert_close(out[0, 0, :, inside], expected.expand(h, -1))
    torch.testing.assert_close(out[0, 1], torch.zeros(h, w, dtype=torch.float64))


def test_shapes_are_checked():
    with pytest.raises(ValueError, match=r"first must have shape \(B, 2, H, W\)"):
        chain_flows(torch.zeros(1, 3, 4, 4), torch.zeros(1, 2, 4, 4))
    with pytest.raises(ValueError, match="differ in shape"):
        chain_flows(torch.zeros(1, 2, 4, 4), torch.zeros(1, 2, 4, 5))


def test_inverted_zoom_flow_maps_every_point_back():
    # A forward motion's flow: points move away from the centre by 5 % of their offset (up to
    # 1.5 px at this size). F(a, b) chained with its inverse F(b, a) must return every point.
    h, w = 16, 48
    ys = (torch.arange(h, dtype=torch.float64) + 0.5) / h - 0.5
    xs = (torch.arange(w, dtype=torch.float64) + 0.5) / w - 0.5
    gy, gx = torch.meshgrid(ys, xs, indexing="ij")
    forward = torch.stack([0.05 * gx, 0.05 * gy])[None]
    inverse = invert_flow(forward)
    # Exactly: the point y of b came from y / 1.05, so F(b, a)(y) = -y * 0.05 / 1.05.
    torch.testing.assert_close(inverse, -forward / 1.05, atol=2e-5, rtol=0)
    # Away from the border (where the sampling clamps) the round trip is the identity.
    round_trip = chain_flows(forward, inverse)[..., 2:-2, 2:-2]
    assert round_trip.abs().max() < 1e-4 * 48  # under 0.005 px
    assert not torch.allclose(inverse, -forward, atol=1e-4)  # more than a sign change


def test_invert_flow_checks_its_input():
    with pytest.raises(ValueError, match=r"flow must have shape \(B, 2, H, W\)"):
        invert_flow(torch.zeros(1, 3, 4, 4))
    with pytest.raises(ValueError, match="iterations must be >= 1"):
        invert_flow(torch.zeros(1, 2, 4, 4), iterations=0)
