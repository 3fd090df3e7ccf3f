"""Auto-masking: a pixel the unwarped source explains better gets the identity error; ties go to the warp."""

from __future__ import annotations

import torch

from savo.losses.appearance import appearance_loss
from savo.losses.total import tc_weight


def _scene(seed=0):
    g = torch.Generator().manual_seed(seed)
    coarse = torch.rand(2, 3, 8, 12, generator=g)
    return torch.nn.functional.interpolate(coarse, size=(32, 48), mode="bilinear", align_corners=False)


def test_static_frames_are_masked_and_give_no_gradient():
    target = _scene()
    source = target.clone()  # the camera stood still
    warped = target.roll(2, -1).requires_grad_(True)  # a warp with some motion: worse than identity
    valid = [torch.ones(2, 1, 32, 48)]
    out = appearance_loss([warped], target, valid, None, sources=source)
    assert float(out["automask"]) < 0.05
    out["ap"].backward()
    assert float(warped.grad.abs().sum()) == 0.0


def test_ties_go_to_the_warp():
    # At initialisation the predicted motion is ~0: warp == source. Masking ties would leave no gradient.
    target = _scene(1)
    source = target.roll(1, -1)
    warped = source.clone().requires_grad_(True)
    out = appearance_loss([warped], target, [torch.ones(2, 1, 32, 48)], None, sources=source)
    assert float(out["automask"]) == 1.0
    out["ap"].backward()
    assert float(warped.grad.abs().sum()) > 0


def test_masking_never_lowers_the_loss_below_the_identity_error():
    target, source = _scene(2), _scene(3)
    valid = [torch.ones(2, 1, 32, 48)]
    bad = appearance_loss([torch.rand(2, 3, 32, 48)], target, valid, None, sources=source)
    identity = appearance_loss([source], target, valid, None)
    assert float(bad["ap"]) <= float(identity["ap"]) + 1e-6


def test_tc_warmup_ramps_linearly():
    assert tc_weight(0.14, 0, 0) == 0.14
    assert tc_weight(0.14, 300, 0) == 0.0
    assert abs(tc_weight(0.14, 300, 150) - 0.07) < 1e-12
    assert tc_weight(0.14, 300, 3000) == 0.14
