"""train.amp=auto: bf16 autocast where it is faster, said in the log and in the saved config."""

from __future__ import annotations

import logging

import pytest
import torch

from savo.config import load_config
from savo.train.step import autocast_context, resolve_amp
from train_helpers import train_run

CPU = torch.device("cpu")


def test_auto_follows_the_device_test_and_the_override(monkeypatch):
    monkeypatch.setenv("SAVO_PRECISION", "bf16")
    assert resolve_amp("auto", CPU) == ("bf16", "SAVO_PRECISION=bf16")
    monkeypatch.setenv("SAVO_PRECISION", "fp32")
    assert resolve_amp("auto", CPU) == ("none", "SAVO_PRECISION=fp32")
    monkeypatch.delenv("SAVO_PRECISION")
    monkeypatch.setattr(torch.cpu, "_is_amx_tile_supported", lambda: False, raising=False)
    monkeypatch.setattr(torch.cpu, "_is_avx512_bf16_supported", lambda: False, raising=False)
    mode, why = resolve_amp("auto", CPU)
    assert mode == "none" and "no bf16 matrix units" in why
    assert resolve_amp("bf16", CPU) == ("bf16", "requested")  # explicit modes are kept
    with pytest.raises(ValueError, match="resolve"):
        autocast_context("auto", CPU)


def test_cpu_preset_trains_in_auto_precision_and_the_paper_preset_in_fp32():
    assert load_config("cpu").train.amp == "auto" and load_config("cpu").train.channels_last is True
    assert load_config("paper").train.amp == "none"


def test_auto_run_logs_its_choice_and_saves_the_resolved_mode(tiny, tmp_path, monkeypatch, caplog):
    monkeypatch.setenv("SAVO_PRECISION", "bf16")
    out = tmp_path / "run"
    with caplog.at_level(logging.INFO, logger="savo"):
        result = train_run(out, tiny + ["train.amp=auto", "train.channels_last=true"], 2)
    assert result.step == 2
    assert "train.amp=auto: bf16 autocast (SAVO_PRECISION=bf16)" in caplog.text
    saved = load_config(out / "config.yaml")
    assert saved.train.amp == "bf16"
