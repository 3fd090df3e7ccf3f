"""savo.infer.step_refine: the photometric refinement of a step's length."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from savo.geometry import inverse_warp
from savo.infer.step_refine import _parabola_minimum, refine_step_length

H, W = 48, 96
K1 = torch.tensor([[60.0, 0.0, 47.5], [0.0, 60.0, 23.5], [0.0, 0.0, 1.0]])


def _texture(seed: int, b: int) -> torch.Tensor:
    """(b, 3, H, W) smooth random texture in [0, 1] (blurred noise: well-defined image gradients)."""
    g = torch.Generator().manual_seed(seed)
    x = torch.rand(b, 3, H // 4, W // 4, generator=g)
    return torch.nn.functional.interpolate(x, size=(H, W), mode="bicubic", align_corners=False).clamp(0, 1)


def _scene(b: int = 2):
    """A target frame made from the source by a known forward step over a sloping depth."""
    source = _texture(0, b)
    rows = torch.linspace(0.0, 1.0, H).view(1, 1, H, 1)
    depth = (12.0 - 8.0 * rows).expand(b, 1, H, W).contiguous()  # near at the bottom, like a road
    T_true = torch.eye(4).repeat(b, 1, 1)
    T_true[:, 2, 3] = 0.6  # forward
    T_true[:, 0, 3] = 0.05
    target, _ = inverse_warp(source, depth, T_true, K1.repeat(b, 1, 1), padding_mode="border")
    return source, target, depth, T_true


def test_recovers_the_true_length_of_a_scaled_step():
    source, target, depth, T_true = _scene(2)
    T_net = T_true.clone()
    T_net[0, :3, 3] *= 0.9  # the network's step 10 % short ...
    T_net[1, :3, 3] *= 1.12  # ... and 12 % long
    fit = refine_step_length(source, target, depth, T_net, K1.repeat(2, 1, 1), window=5)
    assert fit.refined.tolist() == [True, True]
    np.testing.assert_allclose(fit.factor.numpy(), [1 / 0.9, 1 / 1.12], rtol=0.01)
    assert fit.errors.shape == (2, 9) and fit.grid.shape == (9,)
    # the error is lowest at the grid point nearest to the true length
    assert int(fit.errors[0].argmin()) == 6 and int(fit.errors[1].argmin()) == 2


def test_large_frames_are_compared_at_half_size():
    source, target, depth, T_true = _scene(1)
    T_net = T_true.clone()
    T_net[0, :3, 3] *= 0.9
    full = refine_step_length(source, target, depth, T_net, K1[None], window=5, max_pixels=None)
    half = refine_step_length(source, target, depth, T_net, K1[None], window=5, max_pixels=H * W // 2)
    assert float(half.factor[0]) == pytest.approx(1 / 0.9, rel=0.02)
    assert float(half.factor[0]) != float(full.factor[0])  # it did compare other pixels


def test_a_right_step_keeps_its_length():
    source, target, depth, T_true = _scene(1)
    fit = refine_step_length(source, target, depth, T_true, K1[None], window=5)
    assert abs(float(fit.factor[0]) - 1.0) < 0.005


def test_no_motion_is_left_alone():
    """A camera that stands still: every length warps the same, the error is flat."""
    source = _texture(1, 1)
    T = torch.eye(4)[None]
    fit = refine_step_length(source, source.clone(), torch.full((1, 1, H, W), 5.0), T, K1[None], window=5)
    assert not bool(fit.refined[0]) and float(fit.factor[0]) == 1.0


def test_the_factor_stays_within_the_span():
    source, target, depth, T_true = _scene(1)
    T_net = T_true.clone()
    T_net[0, :3, 3] *= 0.5  # twice too short: the best grid point is the upper end
    fit = refine_step_length(source, target, depth, T_net, K1[None], window=5, span=0.2)
    assert float(fit.factor[0]) == pytest.approx(1.2)


def test_parabola_minimum_is_exact_for_a_quadratic():
    grid = torch.linspace(0.8, 1.2, 9)
    errors = torch.stack([(grid - 1.07) ** 2 + 0.1, (grid - 0.93) ** 2])
    np.testing.assert_allclose(_parabola_minimum(grid, errors).numpy(), [1.07, 0.93], atol=1e-5)


def test_rejects_bad_input():
    source, target, depth, T_true = _scene(1)
    with pytest.raises(ValueError, match=r"refine_step_length: depth_target must have shape \(1, 1, 48, 96\)"):
        refine_step_length(source, target, depth[..., :10], T_true, K1[None])
    with pytest.raises(ValueError, match="refine_step_length: K must have shape"):
        refine_step_length(source, target, depth, T_true, K1)
    with pytest.raises(ValueError, match="span must be in"):
        refine_step_length(source, target, depth, T_true, K1[None], span=1.5)
    with pytest.raises(ValueError, match="points must be odd"):
        refine_step_length(source, target, depth, T_true, K1[None], points=4)
