"""The optical flows (Farneback, DIS): direction, units, normalisation and method choice."""

import numpy as np
import pytest

from data_fixtures import texture
from savo.data.flow import (
    DIS,
    FARNEBACK,
    DISParams,
    dense_flow,
    dis_flow,
    farneback_flow,
    flow_params_for,
    normalise_flow,
    to_grey,
)


def _shifted_pair(dx: int, dy: int, h: int = 64, w: int = 192, margin: int = 10):
    big = to_grey(texture(h + 2 * margin, w + 2 * margin, seed=1))
    prev = big[margin : margin + h, margin : margin + w]
    # content moves by (+dx, +dy): next[y + dy, x + dx] = prev[y, x]
    nxt = big[margin - dy : margin - dy + h, margin - dx : margin - dx + w]
    return np.ascontiguousarray(prev), np.ascontiguousarray(nxt)


@pytest.mark.parametrize("method", ["farneback", "dis"])
@pytest.mark.parametrize("dx,dy", [(3, 0), (0, 2), (-2, 1)])
def test_shifted_texture_gives_its_shift(dx, dy, method):
    h, w = 64, 192
    prev, nxt = _shifted_pair(dx, dy, h, w)
    flow = dense_flow(prev, nxt, flow_params_for(method))
    assert flow.shape == (h, w, 2) and flow.dtype == np.float32
    inner = flow[12:-12, 12:-12]
    assert np.median(inner[..., 0]) == pytest.approx(dx, abs=0.15)
    assert np.median(inner[..., 1]) == pytest.approx(dy, abs=0.15)
    norm = normalise_flow(flow, w, h)
    assert np.median(norm[12:-12, 12:-12, 0]) == pytest.approx(dx / w, abs=0.15 / w)
    assert np.median(norm[12:-12, 12:-12, 1]) == pytest.approx(dy / h, abs=0.15 / h)


def test_dis_recovers_motions_that_farneback_underestimates_at_64x192():
    # At 64 px height OpenCV's Farneback stops its pyramid after one level (none under
    # 32 px), so a 9 px motion, common for near pixels at 64x192, is underestimated; DIS's
    # coarse-to-fine patch search recovers it. This is why the CPU preset uses DIS.
    prev, nxt = _shifted_pair(9, 0, margin=16)
    inner = (slice(16, -16), slice(24, -24))
    dis_u = np.median(dis_flow(prev, nxt)[inner][..., 0])
    farneback_u = np.median(farneback_flow(prev, nxt)[inner][..., 0])
    assert dis_u == pytest.approx(9, abs=0.3)
    assert abs(farneback_u - 9) > 1.0


def test_flow_method_names():
    assert flow_params_for("farneback") is FARNEBACK
    assert flow_params_for("dis") is DIS and DIS.as_dict() == {"preset": "medium"}
    with pytest.raises(ValueError, match="unknown flow method 'raft'"):
        flow_params_for("raft")
    a = np.zeros((20, 30), np.uint8)
    with pytest.raises(ValueError, match="unknown preset"):
        dis_flow(a, a, DISParams(preset="slow"))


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
    with pytest.raises(ValueError, match="dis_flow: prev_grey must be an"):
        dis_flow(np.zeros((20, 30, 3), np.uint8), a)
    with pytest.raises(ValueError, match="H, W, 2"):
        normalise_flow(np.zeros((20, 30)), 30, 20)
