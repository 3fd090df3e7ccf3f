"""optim.ema_decay: the moving average of the generator's weights, saved, resumed and used
for inference."""

from __future__ import annotations

import pytest
import torch

from savo.checkpoint_io import inference_weights, load_model
from savo.config import load_config
from savo.errors import ConfigError
from savo.train.checkpoint import export_weights, load_checkpoint
from savo.train.weight_average import WeightAverage
from train_helpers import train_run


def test_average_ramps_up_and_copies_integer_buffers():
    net = torch.nn.Sequential(torch.nn.Linear(2, 2), torch.nn.BatchNorm1d(2))
    with torch.no_grad():
        net[0].weight.fill_(0.0)
    avg = WeightAverage(net, decay=0.9)
    with torch.no_grad():
        net[0].weight.fill_(1.0)
    net[1].num_batches_tracked += 7
    avg.update(net)  # first update: d = min(0.9, 1/10) = 0.1
    assert torch.allclose(avg.shadow["0.weight"], torch.full((2, 2), 0.9))
    assert int(avg.shadow["1.num_batches_tracked"]) == 7
    for _ in range(200):
        avg.update(net)
    assert torch.allclose(avg.shadow["0.weight"], torch.ones(2, 2), atol=1e-6)
    with pytest.raises(ValueError, match="decay must be in"):
        WeightAverage(net, decay=1.0)


def test_ema_decay_outside_range_is_a_config_error():
    with pytest.raises(ConfigError, match=r"optim.ema_decay must be a number in \[0, 1\)"):
        load_config("cpu", ["optim.ema_decay=1"])


def test_run_saves_the_average_and_inference_uses_it(tiny, tmp_path):
    out = tmp_path / "run"
    train_run(out, tiny + ["optim.ema_decay=0.5", "optim.lr=1e-3"], 4)
    ckpt = load_checkpoint(out / "checkpoints" / "last.pt")
    assert ckpt["ema_updates"] == 4 and ckpt["model_ema"] is not None
    name = next(k for k, v in ckpt["model"].items() if v.is_floating_point() and v.dim() > 1)
    assert not torch.equal(ckpt["model_ema"][name], ckpt["model"][name])
    model, _ = load_model(out / "checkpoints" / "last.pt")
    torch.testing.assert_close(model.state_dict()[name], ckpt["model_ema"][name])
    assert inference_weights(ckpt) is ckpt["model_ema"]
    slim = load_checkpoint(export_weights(out / "checkpoints" / "last.pt", tmp_path / "w.pt"))
    torch.testing.assert_close(slim["model_ema"][name], ckpt["model_ema"][name])


def test_resumed_run_continues_the_same_average(tiny, tmp_path):
    over = tiny + ["optim.ema_decay=0.5", "optim.lr=1e-3"]
    train_run(tmp_path / "whole", over, 4)
    train_run(tmp_path / "split", over, 2)
    train_run(tmp_path / "split", [], 4, resume=True)
    a = load_checkpoint(tmp_path / "whole" / "checkpoints" / "last.pt")
    b = load_checkpoint(tmp_path / "split" / "checkpoints" / "last.pt")
    assert a["ema_updates"] == b["ema_updates"] == 4
    for k, v in a["model_ema"].items():
        torch.testing.assert_close(b["model_ema"][k], v, rtol=1e-5, atol=1e-6)


def test_without_ema_checkpoints_carry_none_and_inference_uses_the_model(tiny, tmp_path):
    out = tmp_path / "run"
    train_run(out, tiny, 1)
    ckpt = load_checkpoint(out / "checkpoints" / "last.pt")
    assert ckpt["model_ema"] is None and inference_weights(ckpt) is ckpt["model"]
