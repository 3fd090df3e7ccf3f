"""The total objective and the GAN steps: weights, freezing and where gradients go."""

from __future__ import annotations

import pytest
import torch

from savo.config import load_config
from savo.losses import composite_fake, compute_discriminator_loss, compute_generator_losses
from savo.models import SequenceModel

OVERRIDES = [
    "model.encoder_channels=[8,8,16,16,16,16]",
    "model.code_dim=16",
    "model.lstm_hidden=16",
    "data.height=64",
    "data.width=64",
    "data.seq_len=3",
    "loss.tc_spans=[2]",
    "loss.tc_window=2",
]


def _setup(extra=()):
    torch.manual_seed(0)
    cfg = load_config("paper", OVERRIDES + list(extra))
    model = SequenceModel.from_config(cfg).train()
    images = torch.rand(2, 3, 3, 64, 64)
    flows = torch.randn(2, 3, 2, 64, 64) * 0.01
    K = torch.tensor([[40.0, 0, 31.5], [0, 40.0, 31.5], [0, 0, 1]]).repeat(2, 1, 1)
    return cfg, model, {"images": images, "flows": flows, "K": K}


def test_total_is_the_weighted_sum_of_the_terms():
    cfg, model, batch = _setup(["loss.lambda_ap=0.5", "loss.lambda_smo=0.2", "loss.lambda_tc=0.3", "loss.lambda_gan=0.4"])
    out = model(batch["images"], batch["flows"], batch["K"])
    t = compute_generator_losses(out, batch, cfg, model.discriminator)
    expected = 0.5 * t["ap"] + 0.2 * t["smooth"] + 0.3 * t["tc"] + 0.4 * t["gan_g"]
    assert torch.isclose(t["total"], expected)
    assert all(t[k] > 0 for k in ("ap", "smooth", "tc", "gan_g"))


def test_disabled_terms_are_zero_and_contribute_nothing():
    cfg, model, batch = _setup(["model.use_gan=false", "model.use_tc=false", "model.use_mask=false"])
    out = model(batch["images"], batch["flows"], batch["K"])
    t = compute_generator_losses(out, batch, cfg)
    assert t["gan_g"] == 0 and t["tc"] == 0 and t["mask_reg"] == 0
    assert torch.isclose(t["total"], 0.75 * t["ap"] + 0.1 * t["smooth"])


def test_gan_needs_a_discriminator():
    cfg, model, batch = _setup()
    out = model(batch["images"], batch["flows"], batch["K"])
    with pytest.raises(ValueError, match="discriminator"):
        compute_generator_losses(out, batch, cfg, None)


def test_discriminator_loss_reaches_only_the_discriminator():
    cfg, model, batch = _setup()
    out = model(batch["images"], batch["flows"], batch["K"])
    d = compute_discriminator_loss(model.discriminator, out, batch)
    assert 0 < d["d_real"] < 1 and 0 < d["d_fake"] < 1
    assert not d["d_real"].requires_grad
    d["gan_d"].backward()
    for name, p in model.named_parameters():
        if name.startswith("discriminator."):
            assert p.grad is not None and torch.isfinite(p.grad).all() and p.grad.abs().max() > 0, name
        else:
            assert p.grad is None, name


def test_generator_gan_term_pushes_the_generator_but_not_the_discriminator():
    cfg, model, batch = _setup(["loss.lambda_ap=0", "loss.lambda_smo=0", "loss.lambda_tc=0"])
    out = model(batch["images"], batch["flows"], batch["K"])
    t = compute_generator_losses(out, batch, cfg, model.discriminator)
    t["total"].backward()  # only the GAN term
    assert all(p.grad is None for p in model.discriminator.parameters())
    assert model.depth_net.decoder.outputs["0"].weight.grad.abs().max() > 0
    assert model.pose_net.translation.weight.grad.abs().max() > 0


def test_fake_is_the_target_outside_the_valid_warp():
    warped, target = torch.zeros(1, 3, 4, 4), torch.ones(1, 3, 4, 4)
    valid = torch.zeros(1, 1, 4, 4)
    valid[..., :2] = 1
    fake = composite_fake(warped, valid, target)
    assert (fake[..., :2] == 0).all() and (fake[..., 2:] == 1).all()


def test_tc_warmup_ramps_linearly():
    from savo.losses.total import tc_weight

    assert tc_weight(0.14, 0, 0) == 0.14
    assert tc_weight(0.14, 300, 0) == 0.0
    assert abs(tc_weight(0.14, 300, 150) - 0.07) < 1e-12
    assert tc_weight(0.14, 300, 3000) == 0.14
