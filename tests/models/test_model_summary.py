"""`savo model-summary` and the MAC counter behind it."""

from __future__ import annotations

import json

import torch
from torch import nn

from savo.cli.main import main
from savo.config import load_config
from savo.models.summary import count_macs, summarize

TINY = ["model.encoder_channels=[8,8,16,16,16,16]", "model.code_dim=16", "model.lstm_hidden=16", "data.height=64", "data.width=96"]


def test_mac_counts_of_known_layers():
    conv = nn.Conv2d(3, 8, 3, stride=2, padding=1)
    x = torch.rand(2, 3, 16, 16)
    assert count_macs(conv, lambda: conv(x))[""] == 2 * 8 * 8 * 8 * 3 * 9
    lin = nn.Linear(10, 4)
    assert count_macs(lin, lambda: lin(torch.rand(5, 10)))[""] == 5 * 10 * 4
    lstm = nn.LSTM(6, 5, batch_first=True)
    assert count_macs(lstm, lambda: lstm(torch.rand(2, 3, 6)))[""] == 4 * 5 * (6 + 5) * 2 * 3
    deconv = nn.ConvTranspose2d(4, 2, 4, stride=2, padding=1)
    assert count_macs(deconv, lambda: deconv(torch.rand(1, 4, 5, 5)))[""] == 25 * 4 * 2 * 16


def test_summary_counts_every_enabled_module_and_scales_per_clip():
    cfg = load_config("paper", TINY + ["data.seq_len=9"])
    s = summarize(cfg)
    rows = {r["module"]: r for r in s["modules"]}
    assert list(rows) == ["FlowEncoder", "CodeLSTM", "DepthNet", "PoseMaskNet (pose)", "PoseMaskNet (mask)", "Discriminator"]
    assert rows["DepthNet"]["items_per_clip"] == 9
    assert rows["PoseMaskNet (pose)"]["items_per_clip"] == 8 + 13  # 8 consecutive + 7+5+1 TC pairs
    assert rows["PoseMaskNet (mask)"]["items_per_clip"] == 8
    assert all(r["params"] > 0 and r["macs_per_item"] > 0 for r in rows.values())
    from savo.models import SequenceModel

    model = SequenceModel.from_config(cfg)
    assert s["total_params"] == sum(p.numel() for p in model.parameters())
    assert s["generator_params"] == sum(p.numel() for p in model.generator_parameters())


def test_cli_prints_a_table_of_the_enabled_modules(capsys):
    assert main(["model-summary", "--config", "paper", *TINY]) == 0
    out = capsys.readouterr().out
    for name in ("FlowEncoder", "CodeLSTM", "DepthNet", "PoseMaskNet (pose)", "PoseMaskNet (mask)", "Discriminator", "MACs"):
        assert name in out, name
    assert main(["model-summary", "--config", "ablation/baseline", *TINY]) == 0
    out = capsys.readouterr().out
    assert "DepthNet" in out and "FlowEncoder" not in out and "Discriminator" not in out and "CodeLSTM" not in out


def test_cli_json_and_user_errors(capsys):
    assert main(["model-summary", "--config", "cpu", "--json", *TINY]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["height"] == 64 and data["width"] == 96 and data["inference_macs_per_frame"] > 0
    assert main(["model-summary", "--config", "cpu", "model.no_such_key=1"]) == 2
    assert "no_such_key" in capsys.readouterr().err
