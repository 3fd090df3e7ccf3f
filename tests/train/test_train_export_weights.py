"""export_weights: a weights-only checkpoint that loads as a model and starts --init, not --resume."""

from __future__ import annotations

import torch

from savo.config import load_config
from savo.models.sequence_model import SequenceModel
from savo.train.checkpoint import export_weights, load_checkpoint, load_model, make_checkpoint, save_checkpoint
from savo.train.optim import build_generator_optimizer

TINY = ["model.encoder_channels=[8,8,16,16,16,16]", "model.code_dim=16", "model.lstm_hidden=16", "data.height=64",
        "data.width=96", "data.seq_len=5", "loss.tc_spans=[2,4]", "model.use_gan=true"]


def test_export_keeps_the_weights_and_drops_the_training_state(tmp_path):
    cfg = load_config("cpu", TINY)
    torch.manual_seed(0)
    model = SequenceModel.from_config(cfg)
    disc = model.discriminator
    model.discriminator = None
    opt = build_generator_optimizer(model.parameters(), cfg.optim)
    model(torch.rand(1, 5, 3, 64, 96), 0.01 * torch.randn(1, 5, 2, 64, 96),
          torch.tensor([[60.0, 0, 47.5], [0, 60.0, 31.5], [0, 0, 1]])[None]).pose_vec.sum().backward()
    opt.step()
    full = save_checkpoint(tmp_path / "full.pt",
                           make_checkpoint(step=12, config=cfg, model=model, discriminator=disc, optimizers={"generator": opt}))
    slim = export_weights(full, tmp_path / "slim.pt")
    assert slim.stat().st_size < full.stat().st_size
    state = load_checkpoint(slim)
    assert state["step"] == 12 and state["optimizers"] == {} and state["discriminator"] is not None
    loaded, loaded_cfg = load_model(slim)
    assert loaded_cfg.to_dict() == cfg.to_dict()
    for k, v in model.state_dict().items():
        torch.testing.assert_close(loaded.state_dict()[k], v)
