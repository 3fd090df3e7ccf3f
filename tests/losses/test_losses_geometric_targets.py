"""The geometric targets' loss terms: their values, their confidence weights, no NaN without
targets, and zero-weight no-ops in the total objective."""

from __future__ import annotations

import math

import pytest
import torch

from savo.config import load_config
from savo.geometry.transforms import rotation_angle  # the pose terms' angle
from savo.losses import compute_generator_losses
from savo.losses.geometric_targets import depth_target_error, pose_target_errors
from savo.models import SequenceModel
from test_losses_total import OVERRIDES


def _yaw(deg: float, t=(0.0, 0.0, 1.0)) -> torch.Tensor:
    a = math.radians(deg)
    T = torch.eye(4)
    T[0, 0], T[0, 2], T[2, 0], T[2, 2] = math.cos(a), math.sin(a), -math.sin(a), math.cos(a)
    T[:3, 3] = torch.tensor(t)
    return T


def test_depth_error_is_the_weighted_log_ratio_over_the_pixels_with_a_target():
    target = torch.full((1, 2, 1, 4, 4), 10.0)
    target[:, :, :, :2] = 0.0  # no measurement in the top half
    depth = torch.full_like(target, 20.0)
    depth[:, 1] = 5.0  # frame 1: a factor 2 the other way
    depth[:, :, :, :2] = 1e-3  # wildly wrong where there is no target: must not count
    weight = torch.ones_like(target)
    weight[:, 1] = 0.5  # frame 1 half as confident
    err, total = depth_target_error(depth, target, weight)
    assert float(err) == pytest.approx(math.log(2.0), rel=1e-5)  # both frames |log 2|, whatever their weights
    assert float(total) == pytest.approx(8 * 1.0 + 8 * 0.5)  # the weight of the pixels with targets only
    depth[:, 1] = 10.0  # frame 1 now exact: the mean is frame 0's log 2 at weight 1 of 1.5
    err, _ = depth_target_error(depth, target, weight)
    assert float(err) == pytest.approx(math.log(2.0) / 1.5, rel=1e-5)


def test_no_targets_give_an_exact_zero_and_no_nan():
    depth = torch.rand(1, 3, 1, 4, 4, requires_grad=True) + 0.5
    err, total = depth_target_error(depth, torch.zeros_like(depth), torch.ones_like(depth))
    assert float(err) == 0.0 and float(total) == 0.0
    T = torch.eye(4).repeat(1, 2, 1, 1)
    poses = torch.full((1, 3, 4, 4), float("nan"))  # a failed geometry everywhere
    r, t, w = pose_target_errors(T, poses, torch.zeros(1, 3))
    assert (float(r), float(t), float(w)) == (0.0, 0.0, 0.0)


def test_rotation_angle_is_exact_and_has_a_finite_gradient_at_zero():
    for deg in (0.05, 1.0, 30.0, 170.0):
        assert float(rotation_angle(_yaw(deg)[:3, :3])) == pytest.approx(math.radians(deg), rel=1e-4)
    R = torch.eye(3, requires_grad=True)
    rotation_angle(R).backward()
    assert torch.isfinite(R.grad).all()


def test_pose_errors_compare_consecutive_steps_in_degrees_and_relative_translation():
    poses = torch.stack([torch.eye(4), _yaw(2.0, (0, 0, 1.0)), _yaw(2.0, (0, 0, 1.0)) @ _yaw(1.0, (0, 0, 2.0))])[None]
    exact = torch.stack([_yaw(2.0, (0, 0, 1.0)), _yaw(1.0, (0, 0, 2.0))])[None]
    r, t, w = pose_target_errors(exact, poses, torch.ones(1, 3))
    assert float(r) < 1e-3 and float(t) < 1e-5 and float(w) == 2.0
    # Step 0: 0.5 deg too much yaw and 10 % too long; step 1 exact but weighted 0 (a fallback step).
    wrong = torch.stack([_yaw(2.5, (0, 0, 1.1)), _yaw(1.0, (0, 0, 2.0))])[None]
    r, t, w = pose_target_errors(wrong, poses, torch.tensor([[0.0, 1.0, 0.0]]))
    assert float(r) == pytest.approx(0.5, rel=1e-3) and float(t) == pytest.approx(0.1, rel=1e-3) and float(w) == 1.0


def _setup(extra=()):
    torch.manual_seed(0)
    cfg = load_config("paper", OVERRIDES + list(extra))
    model = SequenceModel.from_config(cfg).train()
    g = torch.Generator().manual_seed(1)
    batch = {
        "images": torch.rand(2, 3, 3, 64, 64, generator=g),
        "flows": torch.randn(2, 3, 2, 64, 64, generator=g) * 0.01,
        "K": torch.tensor([[40.0, 0, 31.5], [0, 40.0, 31.5], [0, 0, 1]]).repeat(2, 1, 1),
        "depth_target": torch.rand(2, 3, 1, 64, 64, generator=g) * 20 + 1,
        "depth_weight": torch.rand(2, 3, 1, 64, 64, generator=g),
        "pose_target": torch.stack([torch.eye(4), _yaw(1.0), _yaw(1.0) @ _yaw(1.0)])[None].repeat(2, 1, 1, 1),
        "pose_weight": torch.ones(2, 3),
    }
    return cfg, model, batch


def test_switched_off_terms_are_logged_and_leave_the_total_as_the_papers():
    cfg, model, batch = _setup()
    out = model(batch["images"], batch["flows"], batch["K"])
    with_targets = compute_generator_losses(out, batch, cfg, model.discriminator)
    plain = {k: v for k, v in batch.items() if not k.startswith(("depth_", "pose_"))}
    without = compute_generator_losses(out, plain, cfg, model.discriminator)
    assert all(float(with_targets[k].detach()) > 0 for k in ("geo_depth", "geo_rot", "geo_trans"))  # measured and logged
    assert all(float(without[k]) == 0.0 for k in ("geo_depth", "geo_rot", "geo_trans"))
    assert torch.equal(with_targets["total"], without["total"])  # weight 0: bit for bit the paper's objective


def test_switched_on_terms_add_their_weighted_values():
    cfg, model, batch = _setup(["loss.lambda_geo_depth=0.3", "loss.lambda_geo_rot=0.2", "loss.lambda_geo_trans=0.5"])
    out = model(batch["images"], batch["flows"], batch["K"])
    on = compute_generator_losses(out, batch, cfg, model.discriminator)
    off_cfg = load_config("paper", OVERRIDES)
    off = compute_generator_losses(out, batch, off_cfg, model.discriminator)
    expected = off["total"] + 0.3 * on["geo_depth"] + 0.2 * on["geo_rot"] + 0.5 * on["geo_trans"]
    assert torch.isclose(on["total"], expected)
    model.zero_grad()
    (0.3 * on["geo_depth"]).backward(retain_graph=True)
    depth_grads = [p.grad for n, p in model.named_parameters() if n.startswith("depth_net.") and p.grad is not None]
    assert depth_grads and any(float(g.abs().sum()) > 0 for g in depth_grads)  # the depth term reaches DepthNet
