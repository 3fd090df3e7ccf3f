"""Farneback flow: direction, units and normalisation."""

import numpy as np
import pytest

from data_fixtures import texture
from savo.data.flow import FARNEBACK, farneback_flow, normalise_flow, to_grey


@pytest.mark.parametrize("dx,dy", [(3, 0), (0, 2), (-2, 1)])
def test_shifted_texture_gives_its_shift(dx, dy):
    h, w = 64, 192
    big = to_grey(texture(h + 20, w + 20, seed=1))
    prev = big[10 : 10 + h, 10 : 10 + w]
    # content moves by (+dx, +dy): next[y + dy, x + dx] = prev[y, x]
    nxt = big[10 - dy : 10 - dy + h, 10 - dx : 10 - dx + w]
    flow = farneback_flow(np.ascontiguousarray(prev), np.ascontiguousarray(nxt))
    assert flow.shape == (h, w, 2) and flow.dtype == np.float32
    inner = flow[12:-12, 12:-12]
    assert np.median(inner[..., 0]) == pytest.approx(dx, abs=0.15)
    assert np.median(inner[..., 1]) == pytest.approx(dy, abs=0.15)
    norm = normalise_flow(flow, w, h)
    assert np.median(norm[12:-12, 12:-12, 0]) == pytest.approx(dx / w, abs=0.15 / w)
    assert np.median(norm[12:-12, 12:-12, 1]) == pytest.approx(dy / h, abs=0.15 / h)


def test_parameters_are_the_documented_ones():
    assert FARNEBACK.as_dict() == dict(
        pyr_scale=0.5, levels=3, winsize=15, iterations=3, poly_n=5, poly_sigma=1.2, flags=0
    )


def test_rejects_colour_or_mismatched_inputs():
    a = np.zeros((20, 30), np.uint8)
    with pytest.raises(ValueError, match="uint8"):
        farneback_flow(np.zeros((20, 30, 3), np.uint8), a)
    with pytest.raises(ValueError, match="sizes differ"):
        farneback_flow(a, np.zeros((20, 31), np.uint8))
    with pytest.raises(ValueError, match="H, W, 2"):
        normalise_flow(np.zeros((20, 30)), 30, 20)
