"""The switches of the motion networks: normalisation, flow into PoseMaskNet, the rotation gain."""

from __future__ import annotations

import pytest
import torch

from savo.config import load_config
from savo.models.sequence_model import SequenceModel

TINY = ["model.encoder_channels=[8,8,16,16,16,16]", "model.code_dim=16", "model.lstm_hidden=16", "data.height=64",
        "data.width=96", "data.seq_len=5", "loss.tc_spans=[2,4]"]


def _model(*overrides):
    return SequenceModel.from_config(load_config("cpu", TINY + list(overrides)))


def _clip(b, n):
    """Random images and flows of a (b, n)-clip at the tiny size, with its intrinsics."""
    images = torch.rand(b, n, 3, 64, 96)
    flows = 0.01 * torch.randn(b, n, 2, 64, 96)
    K = torch.tensor([[60.0, 0, 47.5], [0, 60.0, 31.5], [0, 0, 1]])[None]
    return images, flows, K


def _poses_of_one_pair(*models, b):
    """Each model's PoseMaskNet pose (b, 6) for the same random pair, depths, codes and flow."""
    img_a, img_b = torch.rand(b, 3, 64, 96), torch.rand(b, 3, 64, 96)
    d = torch.full((b, 1, 64, 96), 4.0)
    codes = torch.randn(b, 16), torch.randn(b, 16)
    flow = 0.01 * torch.randn(b, 2, 64, 96)
    with torch.no_grad():
        return [m.pose_net(img_a, d, img_b, d, *codes, with_mask=False, flow=flow)[0] for m in models]


def _count(module, kind):
    return sum(isinstance(m, kind) for m in module.modules())


@pytest.mark.parametrize("norm, kind", [("batch", torch.nn.BatchNorm2d), ("group", torch.nn.GroupNorm)])
def test_norm_switches_build_what_they_say(norm, kind):
    m = _model(f"model.pose_norm={norm}", f"model.flow_norm={norm}", "model.depth_norm=batch")
    assert _count(m.pose_net, kind) > 0 and _count(m.flow_encoder, kind) > 0
    assert _count(m.depth_net, torch.nn.BatchNorm2d) > 0


def test_no_norm_motion_networks_have_none():
    m = _model("model.pose_norm=none", "model.flow_norm=none")
    for net in (m.pose_net, m.flow_encoder):
        assert _count(net, torch.nn.BatchNorm2d) == 0 and _count(net, torch.nn.GroupNorm) == 0
        assert all(c.bias is not None for c in net.modules() if isinstance(c, torch.nn.Conv2d))


def test_pose_flow_changes_the_pose_and_long_spans_use_chained_flow():
    torch.manual_seed(0)
    m = _model("model.pose_uses_flow=true").eval()
    assert m.pose_net.encoder.in_channels == 10
    b, n = 1, 5
    images, flows, K = _clip(b, n)
    with torch.no_grad():
        out = m(images, flows)
        other = m(images, 2 * flows)
    assert not torch.allclose(out.pose_vec, other.pose_vec)  # the flow is read
    pair = m._pair_flows(flows, [0, 1], [2, 2])  # (0, 2) chained, (1, 2) consecutive
    assert pair.shape == (2 * b, 2, 64, 96)
    torch.testing.assert_close(pair[b:], flows[:, 2])
    with pytest.raises(ValueError, match="uses optical flow"):
        m(images, None, K)


def test_streaming_matches_the_clip_forward():
    torch.manual_seed(0)
    m = _model().eval()
    b, n = 1, 5
    images, flows, _ = _clip(b, n)
    with torch.no_grad():
        out = m(images, flows)
        state = None
        for t in range(n):
            step, state = m.step(images[:, t], flows[:, t], state)
            torch.testing.assert_close(step["depth"], out.depth[0][:, t], rtol=1e-4, atol=1e-5)
            if t:
                torch.testing.assert_close(step["pose_vec"], out.pose_vec[:, t - 1], rtol=1e-4, atol=1e-5)


def test_paper_defaults_are_the_literal_form():
    cfg = load_config("paper")
    assert (cfg.model.pose_norm, cfg.model.flow_norm, cfg.model.depth_norm) == ("batch", "batch", "batch")
    assert cfg.model.pose_uses_flow is False and cfg.loss.tc_warmup_steps == 0
    assert cfg.optim.decoupled_weight_decay is False
    assert cfg.model.pose_rotation_gain == 1.0 and cfg.optim.anneal_fraction == 0.0
    cpu = load_config("cpu")
    assert (cpu.model.pose_norm, cpu.model.flow_norm, cpu.model.pose_uses_flow) == ("none", "none", True)


def test_rotation_gain_scales_only_the_rotation_outputs():
    torch.manual_seed(0)
    plain = _model("model.pose_rotation_gain=1").eval()
    gained = _model("model.pose_rotation_gain=5").eval()
    gained.load_state_dict(plain.state_dict())  # same weights: only the output scale differs
    p1, p5 = _poses_of_one_pair(plain, gained, b=2)
    torch.testing.assert_close(p5[:, :3], 5 * p1[:, :3])
    torch.testing.assert_close(p5[:, 3:], p1[:, 3:])


def test_rotation_gain_must_be_positive():
    from savo.errors import ConfigError

    with pytest.raises(ConfigError, match="model.pose_rotation_gain must be a positive number"):
        load_config("cpu", ["model.pose_rotation_gain=0"])
