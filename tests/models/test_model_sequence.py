"""SequenceModel: output shapes, ablation switches, gradients, warping and streaming."""

from __future__ import annotations

import pytest
import torch

from savo.config import load_config
from savo.errors import ConfigError
from savo.geometry import inverse_warp, mat_to_pose_vec, pose_vec_to_mat, resize_intrinsics, warp_depth
from savo.losses import compute_generator_losses
from savo.models import SequenceModel, tc_pairs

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
    assert out["codes"].shape == out["refined_codes"].shape == (1, 3, 16)
    for s in range(4):
        h, w = 128 // 2**s, 416 // 2**s
        assert out["disp"][s].shape == out["depth"][s].shape == (1, 3, 1, h, w)
        assert out["mask"][s].shape == (1, 2, 1, h, w)
        assert out["warped"][s].shape == (1, 2, 3, 128, 416)
        assert out["valid"][s].shape == (1, 2, 1, 128, 416)
    assert out["pose_vec"].shape == (1, 2, 6) and out["T"].shape == (1, 2, 4, 4)
    assert out["tc_pairs"] == {2: [(0, 2)]}
    assert out["tc_direct"][2].shape == out["tc_composed"][2].shape == (1, 1, 6)


@pytest.mark.parametrize("hw", [(64, 96), (64, 64)])
def test_shapes_at_tiny_sizes(hw):
    h, w = hw
    model = SequenceModel.from_config(tiny_config(h=h, w=w, seq_len=5, spans="[2,4]", window=4))
    out = model(*clip(2, 5, h, w))
    assert out["depth"][3].shape == (2, 5, 1, h // 8, w // 8)
    assert out["mask"][0].shape == (2, 4, 1, h, w)
    assert {k: v.shape for k, v in out["tc_direct"].items()} == {2: (2, 3, 6), 4: (2, 1, 6)}


def test_composed_tc_poses_are_products_of_consecutive_transforms():
    model = SequenceModel.from_config(tiny_config(seq_len=5, spans="[2,4]", window=4))
    out = model(*clip(2, 5, 64, 64))
    T = out["T"]
    for span, pairs in out["tc_pairs"].items():
        for k, (i, j) in enumerate(pairs):
            product = T[:, i]
            for m in range(i + 1, j):
                product = product @ T[:, m]
            assert torch.allclose(out["tc_composed"][span][:, k], mat_to_pose_vec(product), atol=1e-6)


def test_span_warp_uses_the_composed_motion_of_every_long_pair():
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
    out = model(images, flows, K, span_warp="composed")
    assert torch.allclose(out["T"][0, 0], pose_vec_to_mat(torch.tensor([0.0, yaw, 0.0, 0.0, 0.0, 0.0])), atol=1e-6)
    assert out["span_pairs"] == [(0, 2), (1, 3), (2, 4), (0, 4)]
    assert len(out["span_warped"]) == len(out["span_valid"]) == 1  # finest scale only
    depth = torch.full((2, 1, 64, 96), 5.0)
    for k, (i, j) in enumerate(out["span_pairs"]):
        T = pose_vec_to_mat(torch.tensor([0.0, (j - i) * yaw, 0.0, 0.0, 0.0, 0.0])).expand(2, 4, 4)
        expected, valid = inverse_warp(images[:, i], depth, T, K)
        assert torch.allclose(out["span_warped"][0][:, k], expected, atol=1e-4), (i, j)
        assert torch.equal(out["span_valid"][0][:, k], valid)
    assert "span_warped" not in model(images, flows, K)  # off unless asked for

    # The direct long-span poses: here the pose net predicts one frame's yaw for any pair.
    both = model(images, flows, K, span_warp="both")
    n = len(out["span_pairs"])
    assert both["span_pairs"] == out["span_pairs"] * 2
    assert torch.allclose(both["span_warped"][0][:, :n], out["span_warped"][0], atol=1e-6)
    one_yaw = pose_vec_to_mat(torch.tensor([0.0, yaw, 0.0, 0.0, 0.0, 0.0])).expand(2, 4, 4)
    for k, (i, _) in enumerate(out["span_pairs"]):
        expected, _ = inverse_warp(images[:, i], depth, one_yaw, K)
        assert torch.allclose(both["span_warped"][0][:, n + k], expected, atol=1e-4)
    no_tc = SequenceModel.from_config(tiny_config(seq_len=5, spans="[2,4]", window=4, extra=["model.use_tc=false"]))
    with pytest.raises(ConfigError, match="direct long-span poses"):
        no_tc(images, flows, K, span_warp="direct")


def test_back_warp_warps_each_next_frame_with_the_inverted_motion():
    # A pure yaw: frame i+1 warped into frame i must turn by minus one frame's yaw, whatever
    # the depths; a forward-only model must not spend the warps.
    cfg = tiny_config(seq_len=4, spans="[2]", window=2)
    model = SequenceModel.from_config(cfg)
    yaw = 0.02
    with torch.no_grad():
        for head in (model.pose_net.rotation, model.pose_net.translation):
            head.weight.zero_()
            head.bias.zero_()
        model.pose_net.rotation.bias[1] = yaw / (model.pose_net.pose_scale * model.pose_net.rotation_gain)
    images, flows, K = clip(2, 4, 64, 96)
    out = model(images, flows, K, back_warp=True)
    assert len(out["back_warped"]) == len(out["back_valid"]) == 1  # finest scale only
    assert out["back_warped"][0].shape == (2, 3, 3, 64, 96)
    minus_yaw = pose_vec_to_mat(torch.tensor([0.0, -yaw, 0.0, 0.0, 0.0, 0.0])).expand(2, 4, 4)
    depth = torch.full((2, 1, 64, 96), 7.0)
    for i in range(3):
        expected, valid = inverse_warp(images[:, i + 1], depth, minus_yaw, K)
        assert torch.allclose(out["back_warped"][0][:, i], expected, atol=1e-4), i
        assert torch.equal(out["back_valid"][0][:, i], valid)
    assert "back_warped" not in model(images, flows, K)

    # With a translation the warp depends on depth: it must be that of frame i, the target.
    with torch.no_grad():
        model.pose_net.translation.bias[2] = 0.3 / model.pose_net.pose_scale
    out = model(images, flows, K, back_warp=True)
    for i in range(3):
        T_back = torch.linalg.inv(out["T"][:, i])
        expected, _ = inverse_warp(images[:, i + 1], out["depth"][0][:, i], T_back, K)
        assert torch.allclose(out["back_warped"][0][:, i], expected, atol=1e-4), i


def test_successor_warps_are_the_inner_targets_backward_warps_at_every_scale():
    torch.manual_seed(0)
    cfg = tiny_config(seq_len=4)
    model = SequenceModel.from_config(cfg).eval()
    images, flows, K = clip(2, 4, 64, 64)
    with torch.no_grad():
        out = model(images, flows, K, successor_warp=True)
    assert len(out["succ_warped"]) == len(out["warped"]) and "back_warped" not in out
    for s, (w_s, v_s) in enumerate(zip(out["succ_warped"], out["succ_valid"])):
        assert w_s.shape == (2, 2, 3, 64, 64) and v_s.shape == (2, 2, 1, 64, 64)
        depth = torch.nn.functional.interpolate(out["disp"][s][:, 1:3].flatten(0, 1), size=(64, 64), mode="bilinear")
        depth = (1.0 / depth).unflatten(0, (2, 2))
        for t in (1, 2):  # frame t+1 warped into frame t with T_t_{t+1}^-1, frame t's depth
            expected, _ = inverse_warp(images[:, t + 1], depth[:, t - 1], torch.linalg.inv(out["T"][:, t]), K)
            assert torch.allclose(w_s[:, t - 1], expected, atol=1e-4), (s, t)


def test_back_appearance_loss_adds_its_weighted_term_and_trains_the_pose():
    torch.manual_seed(0)
    cfg = tiny_config(seq_len=3, extra=["loss.lambda_ap_back=0.5"])
    model = SequenceModel.from_config(cfg).train()
    images, flows, K = clip(2, 3, 64, 64)
    out = model(images, flows, K, back_warp=True)
    losses = compute_generator_losses(out, {"images": images}, cfg, model.discriminator)
    without = compute_generator_losses(out, {"images": images}, tiny_config(seq_len=3), model.discriminator)
    assert losses["ap_back"] > 0 and without["ap_back"] == 0
    assert torch.allclose(losses["total"], without["total"] + 0.5 * losses["ap_back"])
    losses["ap_back"].backward()
    assert model.pose_net.translation.weight.grad.abs().max() > 0
    assert model.pose_net.rotation.weight.grad.abs().max() > 0
    with pytest.raises(ValueError, match="back_warp"):
        compute_generator_losses(model(images, flows, K), {"images": images}, cfg, model.discriminator)


def _moving_model(cfg):
    # A model whose every consecutive pose is a small yaw and a forward step, so that the
    # warps depend on the depths.
    model = SequenceModel.from_config(cfg)
    with torch.no_grad():
        for head in (model.pose_net.rotation, model.pose_net.translation):
            head.weight.zero_()
            head.bias.zero_()
        model.pose_net.rotation.bias[1] = 0.02 / (model.pose_net.pose_scale * model.pose_net.rotation_gain)
        model.pose_net.translation.bias[2] = 0.3 / model.pose_net.pose_scale
    return model


def test_native_warp_resolution_warps_each_scale_at_its_own_size():
    # Scale s: the source area-downsampled to the scale's size, that scale's depth, K resized;
    # the finest scale is the full-resolution warp either way.
    cfg = tiny_config(seq_len=3)
    model = _moving_model(cfg)
    images, flows, K = clip(2, 3, 64, 96)
    full = model(images, flows, K)
    native = model(images, flows, K, warp_resolution="native")
    assert torch.allclose(native["warped"][0], full["warped"][0], atol=1e-6)
    for s in range(1, len(native["warped"])):
        h, w = 64 >> s, 96 >> s
        assert native["warped"][s].shape == (2, 2, 3, h, w) and native["valid"][s].shape == (2, 2, 1, h, w)
        for i in range(2):
            src = torch.nn.functional.interpolate(images[:, i], size=(h, w), mode="area")
            expected, valid = inverse_warp(src, 1.0 / native["disp"][s][:, i + 1], native["T"][:, i], resize_intrinsics(K, (64, 96), (h, w)))
            assert torch.allclose(native["warped"][s][:, i], expected, atol=1e-5), (s, i)
            assert torch.equal(native["valid"][s][:, i], valid)
    losses = compute_generator_losses(native, {"images": images}, load_config("paper", TINY + ["data.seq_len=3", "loss.tc_spans=[2]", "loss.tc_window=2", "loss.warp_resolution=native"]), model.discriminator)
    assert torch.isfinite(losses["total"]) and losses["ap"] > 0
    with pytest.raises(ValueError, match="warp_resolution"):
        model(images, flows, K, warp_resolution="half")


def test_depth_consistency_outputs_and_its_weighted_term():
    torch.manual_seed(0)
    cfg = tiny_config(seq_len=3, extra=["loss.lambda_gc=0.5"])
    model = _moving_model(cfg).train()
    images, flows, K = clip(2, 3, 64, 64)
    out = model(images, flows, K, depth_consistency=True)
    assert out["gc_computed"].shape == out["gc_sampled"].shape == out["gc_valid"].shape == (2, 2, 1, 64, 64)
    for i in range(2):  # target i+1, source i, the consecutive motion
        computed, sampled, valid = warp_depth(out["depth"][0][:, i], out["depth"][0][:, i + 1], out["T"][:, i], K)
        assert torch.allclose(out["gc_computed"][:, i], computed) and torch.allclose(out["gc_sampled"][:, i], sampled)
    losses = compute_generator_losses(out, {"images": images}, cfg, model.discriminator)
    without = compute_generator_losses(out, {"images": images}, tiny_config(seq_len=3), model.discriminator)
    assert losses["gc"] > 0 and without["gc"] == 0
    assert torch.allclose(losses["total"], without["total"] + 0.5 * losses["gc"])
    losses["gc"].backward()
    assert model.pose_net.translation.weight.grad.abs().max() > 0
    assert any(p.grad is not None and p.grad.abs().max() > 0 for p in model.depth_net.parameters())
    assert "gc_computed" not in model(images, flows, K)
    with pytest.raises(ValueError, match="depth_consistency"):
        compute_generator_losses(model(images, flows, K), {"images": images}, cfg, model.discriminator)


def test_span_appearance_loss_trains_the_consecutive_poses():
    torch.manual_seed(0)
    cfg = tiny_config(seq_len=5, spans="[2,4]", window=4, extra=["model.use_tc=false", "loss.lambda_ap_span=0.5"])
    model = SequenceModel.from_config(cfg).train()
    images, flows, K = clip(2, 5, 64, 64)
    out = model(images, flows, K, span_warp="composed")
    losses = compute_generator_losses(out, {"images": images}, cfg, model.discriminator)
    assert losses["ap_span"] > 0 and losses["tc"] == 0
    plain = tiny_config(seq_len=5, spans="[2,4]", window=4, extra=["model.use_tc=false"])
    without = compute_generator_losses(out, {"images": images}, plain, model.discriminator)
    assert torch.allclose(losses["total"], without["total"] + 0.5 * losses["ap_span"])
    losses["ap_span"].backward()  # the long pairs alone move the pose net (no direct long-span pose exists here)
    assert model.pose_net.translation.weight.grad.abs().max() > 0
    assert model.pose_net.rotation.weight.grad.abs().max() > 0
    with pytest.raises(ValueError, match="span_warp"):
        compute_generator_losses(model(images, flows, K), {"images": images}, cfg, model.discriminator)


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
    assert ("codes" in out) == use_code and ("refined_codes" in out) == use_code
    assert ("tc_direct" in out) == use_tc and ("tc_composed" in out) == use_tc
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
    assert "mask" not in out
    losses = compute_generator_losses(out, {"images": images}, cfg, model.discriminator)
    assert losses["mask_reg"] == 0


def test_generator_loss_reaches_every_generator_parameter_and_no_discriminator_parameter():
    torch.manual_seed(0)
    cfg = tiny_config()
    model = SequenceModel.from_config(cfg).train()
    images, flows, K = clip(2, 3, 64, 64)
    out = model(images, flows, K)
    losses = compute_generator_losses(out, {"images": images}, cfg, model.discriminator)
    assert set(losses) == {"ap", "pho", "ssim", "mask_reg", "automask", "smooth", "tc", "epi", "ap_span", "ap_back", "gc", "accel", "slip", "gan_g", "total"}
    assert all(v > 0 for k, v in losses.items() if k not in ("epi", "ap_span", "ap_back", "gc", "accel", "slip"))
    assert losses["epi"] == 0  # loss.lambda_epi is 0 in this config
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
    assert torch.allclose(out["T"], torch.eye(4).expand(2, 2, 4, 4))
    for s in range(4):  # whatever depth each scale predicts
        assert (out["warped"][s] - images[:, :-1]).abs().max() < 1e-3
        assert out["valid"][s].min() == 1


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
            assert torch.allclose(step["depth"], out["depth"][0][:, t], rtol=1e-4, atol=1e-6)
            assert torch.allclose(step["refined_code"], out["refined_codes"][:, t], atol=1e-5)
            if t == 0:
                assert step["T"] is None and step["pose_vec"] is None
            else:
                assert torch.allclose(step["pose_vec"], out["pose_vec"][:, t - 1], atol=1e-6)
                assert torch.allclose(step["T"], out["T"][:, t - 1], atol=1e-6)


def test_channels_last_model_gives_the_same_outputs():
    cfg = tiny_config(extra=["model.use_tc=false"])
    model = SequenceModel.from_config(cfg).eval()
    images, flows, K = clip(1, 3, 64, 64)
    with torch.no_grad():
        ref = model(images, flows, K)
        model = model.to(memory_format=torch.channels_last)
        out = model(images, flows, K)
    assert torch.allclose(ref["depth"][0], out["depth"][0], rtol=1e-4)
    assert torch.allclose(ref["pose_vec"], out["pose_vec"], atol=1e-6)
