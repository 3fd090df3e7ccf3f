"""Config values of the wrong type or out of range (issue 13): a ConfigError naming the key
and the expected type or range; every shipped preset still validates."""

from __future__ import annotations

import pytest

from savo.config import PRESET_DIR, load_config
from savo.errors import ConfigError


def test_every_shipped_preset_loads_and_passes_the_range_checks():
    """Every preset of the package by its name (a glob that found none would check nothing:
    the presets savo's commands name by default must be among them)."""
    presets = sorted(str(p.relative_to(PRESET_DIR).with_suffix("")) for p in PRESET_DIR.rglob("*.yaml"))
    assert {"cpu", "paper"} <= set(presets), f"presets found under {PRESET_DIR}: {presets}"
    failed = {}
    for name in presets:
        try:
            load_config(name)
        except ConfigError as e:
            failed[name] = str(e)
    assert not failed, failed


def test_fields_without_a_default_value_take_their_declared_type():
    cfg = load_config("cpu", ["data.fx=720", "data.root=2011", "optim.grad_clip=5", "data.flow_cache=null"])
    assert cfg.data.fx == 720.0 and isinstance(cfg.data.fx, float)
    assert cfg.data.root == "2011" and cfg.optim.grad_clip == 5.0 and cfg.data.flow_cache is None


@pytest.mark.parametrize(
    "override, message",
    [
        ("data.fx=wide", "data.fx: expected float or null, got 'wide'"),
        ("data.calib=[1, 2]", "data.calib: expected str or null, got [1, 2]"),
        ("data.train_sequences=5", "data.train_sequences: expected list or null, got 5"),
        ("data.seq_len=", "data.seq_len: expected int, got no value (null)"),
        ("optim.lr=fast", "optim.lr: expected float, got 'fast'"),
        ("loss.tc_spans=2", "loss.tc_spans: expected list, got 2"),
        ("optim.lr=0", "optim.lr must be a positive number, got 0.0"),
        ("optim.grad_clip=-1", "optim.grad_clip must be a positive number or null"),
        ("train.keep_last=0", "train.keep_last must be an integer >= 1, got 0"),
        ("train.ckpt_every=0", "train.ckpt_every must be an integer >= 1, got 0"),
        ("data.synth.frames=0", "data.synth.frames must be an integer >= 1, got 0"),
        ("data.frame_step=0", "data.frame_step must be an integer >= 1, got 0"),
        ("model.code_dim=-8", "model.code_dim must be an integer >= 1, got -8"),
        ("model.encoder_channels=[8,0,16,16,16,16]", "model.encoder_channels must be positive integers"),
        ("loss.tc_spans=[]", "loss.tc_spans must be a list of integers >= 1, got []"),
        ("model.max_depth=0.005", "model.max_depth must be larger than model.min_depth"),
        ("model.depth_init=500", "model.depth_init must lie between model.min_depth and model.max_depth (0.01, 100.0)"),
        ("model.depth_init=deep", "model.depth_init: expected float or null, got 'deep'"),
        ("data.zoom_max=0.5", "data.zoom_max must be >= 1"),
        ("loss.tc_warmup_steps=-1", "loss.tc_warmup_steps must be an integer >= 0 (0: no warm-up), got -1"),
        ("loss.lambda_ap_span=-1", "loss.lambda_ap_span must be a number >= 0, got -1.0"),
        ("data.flow_method=raft", "data.flow_method must be farneback or dis, got 'raft'"),
    ],
)
def test_wrong_type_or_range_names_the_key(override, message):
    with pytest.raises(ConfigError) as info:
        load_config("cpu", [override])
    assert message in str(info.value)


def test_long_span_appearance_needs_a_clip_long_enough_for_its_spans():
    with pytest.raises(ConfigError, match="none fits a clip of data.seq_len=2 frames"):
        load_config("cpu", ["loss.lambda_ap_span=0.5", "model.use_tc=false", "data.seq_len=2"])
    assert load_config("cpu", ["loss.lambda_ap_span=0.5", "model.use_tc=false", "data.seq_len=3"]).loss.lambda_ap_span == 0.5
