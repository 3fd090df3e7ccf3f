"""The four networks of Sec. 3 / 4.1 on their own: shapes, ranges and switched-off parts."""

from __future__ import annotations

import pytest
import torch

from savo.errors import ConfigError
from savo.models import ConvEncoder, DepthNet, Discriminator, FlowEncoder, PoseMaskNet

TINY = [8, 8, 16, 16, 16, 16]


def test_encoder_levels_at_paper_size_are_ceil_halvings():
    enc = ConvEncoder(3, TINY)
    feats = enc(torch.rand(1, 3, 128, 416))
    assert [tuple(f.shape[-2:]) for f in feats] == [(64, 208), (32, 104), (16, 52), (8, 26), (4, 13), (2, 7)]
    assert [f.shape[1] for f in feats] == TINY


def test_encoder_rejects_wrong_number_of_widths():
    with pytest.raises(ConfigError, match="6 positive integers"):
        ConvEncoder(3, [8, 8, 8])


@pytest.mark.parametrize("hw", [(128, 416), (64, 96), (64, 64)])
def test_depth_net_scales_and_range(hw):
    h, w = hw
    net = DepthNet(TINY, code_dim=16, min_depth=0.1, max_depth=100.0)
    disps, depths = net(torch.rand(2, 3, h, w), torch.randn(2, 16))
    assert [tuple(d.shape) for d in depths] == [(2, 1, h // 2**s, w // 2**s) for s in range(4)]
    for disp, depth in zip(disps, depths):
        assert torch.allclose(disp * depth, torch.ones_like(disp))
        assert depth.min() >= 0.1 - 1e-6 and depth.max() <= 100.0 + 1e-3


def test_depth_init_sets_the_untrained_depth_and_leaves_room_below_it():
    # The CPU preset's range: an untrained net starts at 0.2 (as the midpoint of 0.1..100
    # does), but can later predict 20x nearer than that instead of 2x.
    torch.manual_seed(0)
    net = DepthNet(TINY, code_dim=None, min_depth=0.01, max_depth=100.0, init_depth=0.2).eval()
    mid = DepthNet(TINY, code_dim=None, min_depth=0.1, max_depth=100.0).eval()
    no_init = DepthNet(TINY, code_dim=None, min_depth=0.01, max_depth=100.0).eval()
    image = torch.rand(2, 3, 64, 96)
    with torch.no_grad():
        depths, depths_mid, depths_no_init = net(image)[1], mid(image)[1], no_init(image)[1]
    for d, d_mid, d_no in zip(depths, depths_mid, depths_no_init):
        assert float(d.median()) == pytest.approx(0.2, rel=0.15) and float(d_mid.median()) == pytest.approx(0.2, rel=0.15)
        assert float(d_no.median()) == pytest.approx(0.02, rel=0.15)  # the midpoint of 0.01..100
    assert 0.2 / net.min_depth == pytest.approx(20.0) and 0.2 / mid.min_depth == pytest.approx(2.0)
    with pytest.raises(ValueError, match="init_depth must lie between"):
        DepthNet(TINY, code_dim=None, min_depth=0.1, max_depth=100.0, init_depth=0.05)


def test_depth_net_code_changes_depth_and_baseline_has_no_code_parameters():
    net = DepthNet(TINY, code_dim=16).eval()
    image = torch.rand(1, 3, 64, 64)
    code = torch.randn(1, 16, requires_grad=True)
    (grad,) = torch.autograd.grad(net(image, code)[1][0].sum(), code)
    assert grad.abs().sum() > 0  # the depth depends on the code
    with_code = sum(p.numel() for p in net.parameters())
    baseline = DepthNet(TINY, code_dim=None).eval()
    without = sum(p.numel() for p in baseline.parameters())
    # Exactly the code's input weights of the first decoder conv are gone.
    assert with_code - without == 16 * TINY[-2] * 9
    baseline(image)  # runs without a code
    with pytest.raises(ValueError, match="without a code"):
        baseline(image, torch.zeros(1, 16))


def test_flow_encoder_gives_one_code_per_flow():
    enc = FlowEncoder(TINY, code_dim=32)
    codes = enc(torch.randn(3, 2, 64, 96) * 0.01)
    assert codes.shape == (3, 32)


def test_pose_mask_net_shapes_and_mask_switch():
    net = PoseMaskNet(TINY, code_dim=16, use_mask=True)
    img, depth, code = torch.rand(4, 3, 64, 96), torch.rand(4, 1, 64, 96) * 10 + 1, torch.randn(4, 16)
    pose, masks = net(img, depth, img, depth, code, code)
    assert pose.shape == (4, 6)
    assert [tuple(m.shape) for m in masks] == [(4, 1, 64 // 2**s, 96 // 2**s) for s in range(4)]
    assert all(((m > 0) & (m < 1)).all() for m in masks)
    _, some = net(img, depth, img, depth, code, code, mask_items=2)
    assert some[0].shape[0] == 2
    assert net(img, depth, img, depth, code, code, with_mask=False)[1] is None

    no_mask = PoseMaskNet(TINY, code_dim=None, use_mask=False)
    assert no_mask.mask_decoder is None
    assert not any(n.startswith("mask_decoder") for n, _ in no_mask.named_parameters())
    assert no_mask(img, depth, img, depth)[1] is None


def test_pose_net_input_is_invariant_to_the_global_depth_scale():
    net = PoseMaskNet(TINY, code_dim=None, use_mask=False, pose_scale=1.0).eval()
    img_a, img_b = torch.rand(2, 3, 64, 64), torch.rand(2, 3, 64, 64)
    d_a, d_b = torch.rand(2, 1, 64, 64) * 20 + 1, torch.rand(2, 1, 64, 64) * 20 + 1
    p1, _ = net(img_a, d_a, img_b, d_b)
    p2, _ = net(img_a, 7.0 * d_a, img_b, 7.0 * d_b)
    same = (p1 - p2).abs().max()
    # ...but not to the relative scale between the two frames.
    p3, _ = net(img_a, 2.0 * d_a, img_b, d_b)
    changed = (p1 - p3).abs().max()
    assert same < 1e-5 and changed > 100 * same + 1e-5, (same, changed)


def test_pose_scale_keeps_initial_motions_small():
    """The same untrained weights with pose_scale 1 and 0.01: the outputs are exactly 0.01
    times the unscaled ones (one float32 product: 1e-6 relative), and so small motions
    where the unscaled head gives large ones (measured: up to 0.25 rad, 14 degrees, and
    0.25 units unscaled; 0.0025 scaled, bound 0.005)."""
    torch.manual_seed(0)
    scaled = PoseMaskNet(TINY, code_dim=None, use_mask=False, pose_scale=0.01).eval()
    unscaled = PoseMaskNet(TINY, code_dim=None, use_mask=False, pose_scale=1.0).eval()
    unscaled.load_state_dict(scaled.state_dict())
    gen = torch.Generator().manual_seed(1)
    a, b, ones = torch.rand(2, 3, 64, 64, generator=gen), torch.rand(2, 3, 64, 64, generator=gen), torch.ones(2, 1, 64, 64)
    with torch.no_grad():
        pose, _ = scaled(a, ones, b, ones)
        raw, _ = unscaled(a, ones, b, ones)
    torch.testing.assert_close(pose, 0.01 * raw, rtol=1e-6, atol=0.0)
    assert raw.abs().max() > 0.1 and pose.abs().max() < 0.005, (raw, pose)


def test_discriminator_outputs_one_logit_per_image():
    disc = Discriminator(TINY)
    logits = disc(torch.rand(5, 3, 64, 96), torch.rand(5, 3, 64, 96))
    assert logits.shape == (5, 1)
    with pytest.raises(ValueError):
        disc(torch.rand(5, 3, 64, 96), torch.rand(5, 3, 64, 64))


def test_fold_batchnorm_keeps_the_outputs_and_removes_every_batchnorm():
    from savo.models.layers import fold_batchnorm

    torch.manual_seed(0)
    net = DepthNet(TINY, code_dim=16)
    with torch.no_grad():  # eval-mode statistics that are not the identity
        for m in net.modules():
            if isinstance(m, torch.nn.BatchNorm2d):
                m.running_mean.uniform_(-0.3, 0.3)
                m.running_var.uniform_(0.3, 2.0)
                m.weight.uniform_(0.5, 1.5)
                m.bias.uniform_(-0.2, 0.2)
    net.eval()
    n_bn = sum(isinstance(m, torch.nn.BatchNorm2d) for m in net.modules())
    image, code = torch.rand(2, 3, 64, 96), torch.randn(2, 16)
    with torch.no_grad():
        before = net(image, code)[1]
        assert fold_batchnorm(net) == n_bn > 0
        after = net(image, code)[1]
    assert not any(isinstance(m, torch.nn.BatchNorm2d) for m in net.modules())
    for a, b in zip(before, after):
        assert torch.allclose(a, b, rtol=1e-4, atol=1e-6)


def test_fold_batchnorm_refuses_a_module_in_training_mode():
    from savo.models.layers import fold_batchnorm

    with pytest.raises(ValueError, match="training mode"):
        fold_batchnorm(DepthNet(TINY, code_dim=None).train())
