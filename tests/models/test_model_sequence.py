"""SequenceModel: output shapes, ablation switches, gradients, warping and streaming."""

from __future__ import annotations

import pytest
import torch

from savo.config import load_config
from savo.geometry import inverse_warp, mat_to_pose_vec, pose_vec_to_mat
from savo.losses import compute_generator_losses
from savo.models import SequenceModel, tc_pairs
from savo.models.sequence_model import chain_poses, warp_frames

TINY = ["model.encoder_channels=[8,8,16,16,16,16]", "model.code_dim=16", "model.lstm_hidden=16"]

ABLATIONS = {
    # preset: (use_code, use_lstm, use_gan, use_tc)
    "ablation/baseline": (False, False, False, False),
    "ablation/code": (True, False, False, False),
    "ablation/code_gan": (True, False, True, False),
    "ablation/code_lstm": (True, True, False, False),
    "ablation/code_gan_lstm": (True, True, True, False),
    "ablation/full": (True, True, True, True),
}


def tiny_config(preset="paper", h=64, w=64, seq_len=3, spans="[2]", window=2, extra=()):
    return load_config(
        preset,
        TINY
        + [f"data.height={h}", f"data.width={w}", f"data.seq_len={seq_len}", f"loss.tc_spans={spans}", f"loss.tc_window={window}"]
        + list(extra),
    )


def clip(b, length, h, w, seed=0):
    g = torch.Generator().manual_seed(seed)
    images = torch.rand(b, length, 3, h, w, generator=g)
    flows = torch.randn(b, length, 2, h, w, generator=g) * 0.01
    K = torch.tensor([[0.6 * w, 0.0, (w - 1) / 2], [0.0, 0.6 * w, (h - 1) / 2], [0.0, 0.0, 1.0]]).repeat(b, 1, 1)
    return images, flows, K


def test_tc_pairs_definition():
    pairs = tc_pairs(9, [2, 4, 8], 8)
    assert pairs[2] == [(i, i + 2) for i in range(7)]
    assert pairs[4] == [(i, i + 4) for i in range(5)]
    assert pairs[8] == [(0, 8)]
    # Paper clip of 15 frames: windows 0..8 and 8..14; span 8 only fits the first.
    pairs = tc_pairs(15, [2, 4, 8], 8)
    assert pairs[2] == [(i, i + 2) for i in range(7)] + [(i, i + 2) for i in range(8, 13)]
    assert pairs[4] == [(i, i + 4) for i in range(5)] + [(i, i + 4) for i in range(8, 11)]
    assert pairs[8] == [(0, 8)]
    assert 8 not in tc_pairs(5, [2, 4, 8], 8)


def test_shapes_at_paper_size():
    cfg = tiny_config(h=128, w=416, seq_len=3)
    model = SequenceModel.from_config(cfg)
    images, flows, K = clip(1, 3, 128, 416)
    out = model(images, flows, K)
    assert out.codes.shape == out.refined_codes.shape == (1, 3, 16)
    for s in range(4):
        h, w = 128 // 2**s, 416 // 2**s
        assert out.disp[s].shape == out.depth[s].shape == (1, 3, 1, h, w)
        assert out.mask[s].shape == (1, 2, 1, h, w)
        assert out.warped[s].shape == (1, 2, 3, 128, 416)
        assert out.valid[s].shape == (1, 2, 1, 128, 416)
    assert out.pose_vec.shape == (1, 2, 6) and out.T.shape == (1, 2, 4, 4)
    assert out.tc_pairs == {2: [(0, 2)]}
    assert out.tc_direct[2].shape == out.tc_composed[2].shape == (1, 1, 6)


@pytest.mark.parametrize("hw", [(64, 96), (64, 64)])
def test_shapes_at_tiny_sizes(hw):
    h, w = hw
    model = SequenceModel.from_config(tiny_config(h=h, w=w, seq_len=5, spans="[2,4]", window=4))
    out = model(*clip(2, 5, h, w))
    assert out.depth[3].shape == (2, 5, 1, h // 8, w // 8)
    assert out.mask[0].shape == (2, 4, 1, h, w)
    assert {k: v.shape for k, v in out.tc_direct.items()} == {2: (2, 3, 6), 4: (2, 1, 6)}


def test_composed_tc_poses_are_products_of_consecutive_transforms():
    model = SequenceModel.from_config(tiny_config(seq_len=5, spans="[2,4]", window=4))
    out = model(*clip(2, 5, 64, 64))
    T = out.T
    for span, pairs in out.tc_pairs.items():
        for k, (i, j) in enumerate(pairs):
            product = T[:, i]
            for m in range(i + 1, j):
                product = product @ T[:, m]
            assert torch.allclose(out.tc_composed[span][:, k], mat_to_pose_vec(product), atol=1e-6)


def test_span_warps_use_the_composed_motion_of_every_long_pair():
    # A pure yaw warps the same way at every depth, so the long pair (i, j) must be frame i
    # warped by (j - i) times one frame's yaw, whatever the predicted depths.
    cfg = tiny_config(seq_len=5, spans="[2,4]", window=4)
    model = SequenceModel.from_config(cfg)
    yaw = 0.02
    with torch.no_grad():  # every consecutive pose: the same yaw, no translation
        for head in (model.pose_net.rotation, model.pose_net.translation):
            head.weight.zero_()
            head.bias.zero_()
        model.pose_net.rotation.bias[1] = yaw / (model.pose_net.pose_scale * model.pose_net.rotation_gain)
    images, flows, K = clip(2, 5, 64, 96)
    out = model(images, flows, K)
    assert torch.allclose(out.T[0, 0], pose_vec_to_mat(torch.tensor([0.0, yaw, 0.0, 0.0, 0.0, 0.0])), atol=1e-6)
    pairs = [p for ps in tc_pairs(5, [2, 4], 4).values() for p in ps]
    assert pairs == [(0, 2), (1, 3), (2, 4), (0, 4)]
    src, tgt = [i for i, _ in pairs], [j for _, j in pairs]
    warped, valid_maps = warp_frames(images, out.disp[:1], chain_poses(out.T, src, tgt), K, src, tgt)
    assert len(warped) == len(valid_maps) == 1  # the scales given: the finest only
    depth = torch.full((2, 1, 64, 96), 5.0)
    for k, (i, j) in enumerate(pairs):
        T = pose_vec_to_mat(torch.tensor([0.0, (j - i) * yaw, 0.0, 0.0, 0.0, 0.0])).expand(2, 4, 4)
        expected, valid = inverse_warp(images[:, i], depth, T, K)
        assert torch.allclose(warped[0][:, k], expected, atol=1e-4), (i, j)
        assert torch.equal(valid_maps[0][:, k], valid)


def test_span_appearance_loss_trains_the_consecutive_poses():
    torch.manual_seed(0)
    cfg = tiny_config(seq_len=5, spans="[2,4]", window=4, extra=["model.use_tc=false", "loss.lambda_ap_span=0.5"])
    model = SequenceModel.from_config(cfg).train()
    images, flows, K = clip(2, 5, 64, 64)
    out = model(images, flows, K)
    losses = compute_generator_losses(out, {"images": images, "K": K}, cfg, model.discriminator)
    assert losses["ap_span"] > 0 and losses["tc"] == 0
    plain = tiny_config(seq_len=5, spans="[2,4]", window=4, extra=["model.use_tc=false"])
    without = compute_generator_losses(out, {"images": images, "K": K}, plain, model.discriminator)
    assert torch.allclose(losses["total"], without["total"] + 0.5 * losses["ap_span"])
    losses["ap_span"].backward()  # the long pairs alone move the pose net (no direct long-span pose exists here)
    assert model.pose_net.translation.weight.grad.abs().max() > 0
    assert model.pose_net.rotation.weight.grad.abs().max() > 0


@pytest.mark.parametrize("preset", sorted(ABLATIONS))
def test_each_ablation_preset_builds_only_its_components(preset):
    use_code, use_lstm, use_gan, use_tc = ABLATIONS[preset]
    cfg = tiny_config(preset)
    assert (cfg.model.use_code, cfg.model.use_lstm, cfg.model.use_gan, cfg.model.use_tc) == ABLATIONS[preset]
    model = SequenceModel.from_config(cfg)
    names = {n.split(".")[0] for n, _ in model.named_parameters()}
    expected = {"depth_net", "pose_net"} | ({"flow_encoder"} if use_code else set())
    expected |= ({"code_lstm"} if use_lstm else set()) | ({"discriminator"} if use_gan else set())
    assert names == expected
    assert set(model.components()) == expected
    assert (model.depth_net.code_dim is not None) == use_code
    assert (model.pose_net.code_dim is not None) == use_code
    assert model.discriminator_parameters() == ([] if not use_gan else list(model.discriminator.parameters()))
    gen = {id(p) for p in model.generator_parameters()}
    assert gen.isdisjoint(id(p) for p in model.discriminator_parameters())
    assert len(gen) + len(model.discriminator_parameters()) == len(list(model.parameters()))

    images, flows, K = clip(2, 3, 64, 64)
    out = model(images, flows if use_code else None, K)
    assert (out.codes is not None) == use_code and (out.refined_codes is not None) == use_code
    assert bool(out.tc_direct) == use_tc and bool(out.tc_composed) == use_tc and bool(out.tc_pairs) == use_tc
    losses = compute_generator_losses(out, {"images": images}, cfg, model.discriminator)
    assert torch.isfinite(losses["total"])
    if not use_tc:
        assert losses["tc"] == 0
    if not use_gan:
        assert losses["gan_g"] == 0
    if not use_code:
        with pytest.raises(ValueError):
            SequenceModel.from_config(tiny_config("ablation/code"))(images, None, K)


def test_mask_and_pose_code_switches():
    cfg = tiny_config(extra=["model.use_mask=false", "model.pose_uses_code=false"])
    model = SequenceModel.from_config(cfg)
    assert model.pose_net.mask_decoder is None and model.pose_net.code_dim is None
    assert not any("mask_decoder" in n for n, _ in model.named_parameters())
    images, flows, K = clip(2, 3, 64, 64)
    out = model(images, flows, K)
    assert out.mask is None
    losses = compute_generator_losses(out, {"images": images}, cfg, model.discriminator)
    assert losses["mask_reg"] == 0


def test_generator_loss_reaches_every_generator_parameter_and_no_discriminator_parameter():
    torch.manual_seed(0)
    cfg = tiny_config()
    model = SequenceModel.from_config(cfg).train()
    images, flows, K = clip(2, 3, 64, 64)
    out = model(images, flows, K)
    losses = compute_generator_losses(out, {"images": images}, cfg, model.discriminator)
    assert set(losses) == {"ap", "pho", "ssim", "mask_reg", "smooth", "tc", "ap_span", "accel", "slip", "gan_g", "geo_depth", "geo_rot", "geo_trans", "total"}
    assert all(v > 0 for k, v in losses.items() if k not in ("ap_span", "accel", "slip", "geo_depth", "geo_rot", "geo_trans"))  # 0 in the paper preset, no targets
    losses["total"].backward()
    for name, p in model.named_parameters():
        if name.startswith("discriminator."):
            assert p.grad is None, name
            assert p.requires_grad, name  # the freeze was undone
        else:
            assert p.grad is not None and torch.isfinite(p.grad).all(), name
            assert p.grad.abs().max() > 0, name


def test_identity_pose_warps_every_frame_onto_its_source():
    cfg = tiny_config(extra=["model.use_tc=false"])
    model = SequenceModel.from_config(cfg)
    with torch.no_grad():  # zero the pose heads: every T is the identity
        for head in (model.pose_net.rotation, model.pose_net.translation):
            head.weight.zero_()
            head.bias.zero_()
    images, flows, K = clip(2, 3, 64, 96)  # non-square: catches a swapped u/v
    out = model(images, flows, K)
    assert torch.allclose(out.T, torch.eye(4).expand(2, 2, 4, 4))
    for s in range(4):  # whatever depth each scale predicts
        assert (out.warped[s] - images[:, :-1]).abs().max() < 1e-3
        assert out.valid[s].min() == 1


def test_streaming_step_equals_clip_forward_in_eval_mode():
    torch.manual_seed(0)
    cfg = tiny_config(seq_len=4)
    model = SequenceModel.from_config(cfg)
    # Non-trivial BatchNorm statistics, then eval mode.
    model.train()
    with torch.no_grad():
        model(*clip(2, 4, 64, 64, seed=1))
    model.eval()
    images, flows, K = clip(2, 4, 64, 64)
    with torch.no_grad():
        out = model(images, flows, K)
        state = None
        for t in range(4):
            step, state = model.step(images[:, t], flows[:, t], state)
            assert torch.allclose(step["depth"], out.depth[0][:, t], rtol=1e-4, atol=1e-6)
            assert torch.allclose(step["refined_code"], out.refined_codes[:, t], atol=1e-5)
            if t == 0:
                assert step["T"] is None and step["pose_vec"] is None
            else:
                assert torch.allclose(step["pose_vec"], out.pose_vec[:, t - 1], atol=1e-6)
                assert torch.allclose(step["T"], out.T[:, t - 1], atol=1e-6)


def test_channels_last_model_gives_the_same_outputs():
    cfg = tiny_config(extra=["model.use_tc=false"])
    model = SequenceModel.from_config(cfg).eval()
    images, flows, K = clip(1, 3, 64, 64)
    with torch.no_grad():
        ref = model(images, flows, K)
        model = model.to(memory_format=torch.channels_last)
        out = model(images, flows, K)
    assert torch.allclose(ref.depth[0], out.depth[0], rtol=1e-4)
    assert torch.allclose(ref.pose_vec, out.pose_vec, atol=1e-6)
