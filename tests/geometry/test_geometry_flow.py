"""chain_flows: F(a, c) from F(a, b) and F(b, c), in normalised units."""

from __future__ import annotations

import pytest
import torch

from savo.geometry import chain_flows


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
