"""Presets, dotted overrides and the errors a user sees for a bad config."""

from __future__ import annotations

import pytest
import yaml

from savo.config import PRESET_DIR, load_config, save_config
from savo.errors import ConfigError


def test_paper_preset_holds_the_papers_numbers():
    cfg = load_config("paper")
    assert (cfg.data.height, cfg.data.width, cfg.data.seq_len) == (128, 416, 15)
    assert cfg.model.code_dim == 128
    assert (cfg.loss.alpha_ssim, cfg.loss.ssim_window) == (0.85, 10)
    assert (cfg.loss.lambda_ap, cfg.loss.lambda_smo, cfg.loss.lambda_tc, cfg.loss.lambda_gan) == (0.75, 0.1, 0.14, 0.01)
    assert cfg.loss.tc_spans == [2, 4, 8]
    o = cfg.optim
    assert (o.beta1, o.beta2, o.lr, o.lr_step, o.lr_gamma) == (0.9, 0.99, 1e-4, 15000, 0.5)
    assert (o.batch_size, o.weight_decay, o.max_steps) == (4, 3e-4, 100000)
    assert all((cfg.model.use_code, cfg.model.use_lstm, cfg.model.use_gan, cfg.model.use_tc))
    assert cfg.data.flow_method == "farneback"


def test_cpu_preset_trains_the_papers_components_but_the_gan():
    # Measured in docs/experiments/rounds.md ("The GAN"): at the demo's budget the GAN costs pose.
    m = load_config("cpu").model
    assert (m.use_code, m.use_lstm, m.use_gan, m.use_tc) == (True, True, False, True)
    assert load_config("cpu", ["model.use_gan=true"]).model.use_gan is True


def test_cpu_preset_uses_dis_flow_and_farneback_is_one_override_away():
    # Measured in docs/experiments/rounds.md (eighth round): DIS recovers the near pixels' motion at 64x192.
    assert load_config("cpu").data.flow_method == "dis"
    assert load_config("cpu", ["data.flow_method=farneback"]).data.flow_method == "farneback"


# The rows of Tables 3-4: (code, lstm, gan, tc).
ABLATION_ROWS = {
    "baseline": (False, False, False, False),
    "code": (True, False, False, False),
    "code_gan": (True, False, True, False),
    "code_lstm": (True, True, False, False),
    "code_gan_lstm": (True, True, True, False),
    "full": (True, True, True, True),
}


@pytest.mark.parametrize("row", sorted(ABLATION_ROWS))
def test_each_ablation_row_is_one_preset_on_top_of_the_paper(row):
    cfg = load_config(f"ablation/{row}")
    m = cfg.model
    assert (m.use_code, m.use_lstm, m.use_gan, m.use_tc) == ABLATION_ROWS[row]
    paper = load_config("paper")
    assert cfg.optim == paper.optim and cfg.loss == paper.loss and cfg.data == paper.data


def test_dotted_overrides_parse_yaml_values():
    cfg = load_config("cpu", ["optim.lr=3e-4", "model.use_gan=true", "loss.tc_spans=[2]", "data.synth.seed=7"])
    assert cfg.optim.lr == pytest.approx(3e-4) and isinstance(cfg.optim.lr, float)
    assert cfg.model.use_gan is True  # the cpu preset has it off
    assert cfg.loss.tc_spans == [2]
    assert cfg.data.synth.seed == 7


@pytest.mark.parametrize(
    "override, message",
    [
        ("model.use_gann=false", "unknown key 'use_gann'"),
        ("model.use_gan=3", "expected true or false"),
        ("data.seq_len=abc", "expected int"),
        ("nodots=1", "expected section.key=value"),
        ("data.height=100", "multiples of 32"),
        ("data.seq_len=5", "needs data.seq_len > 8"),
        ("model.use_code=false", "use_lstm=true needs model.use_code=true"),
    ],
)
def test_bad_overrides_name_the_key_and_the_problem(override, message):
    with pytest.raises(ConfigError, match=message.replace("(", r"\(").replace(")", r"\)")):
        load_config("paper", [override])


def test_unknown_preset_lists_the_presets():
    with pytest.raises(ConfigError, match="presets:.*paper"):
        load_config("no_such_preset")


def test_base_chain_and_saved_config_round_trip(tmp_path):
    child = tmp_path / "mine.yaml"
    child.write_text(f"base: {PRESET_DIR / 'paper.yaml'}\noptim:\n  batch_size: 8\n")
    cfg = load_config(child)
    assert cfg.optim.batch_size == 8 and cfg.optim.lr == 1e-4
    saved = tmp_path / "run" / "config.yaml"
    save_config(cfg, saved)
    assert load_config(saved) == cfg
    assert yaml.safe_load(saved.read_text())["optim"]["batch_size"] == 8


def test_malformed_yaml_names_the_file(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("model: [unclosed\n")
    with pytest.raises(ConfigError, match="bad.yaml: not valid YAML"):
        load_config(bad)


# ----------------------------------------------------------------- removed options


def test_a_removed_option_at_its_off_value_is_dropped(caplog):
    import logging

    from savo.config import RETIRED_OPTIONS, config_from_dict

    with caplog.at_level(logging.DEBUG, logger="savo.config"):
        cfg = load_config("cpu", ["loss.automask=false", "optim.ema_decay=0", "data.flip_prob=0.0", "loss.epi_start_step=150"])
    assert cfg == load_config("cpu")
    assert "loss.automask=False is a removed option" in caplog.text
    for dotted in RETIRED_OPTIONS:
        section, key = dotted.split(".")
        assert not hasattr(getattr(cfg, section), key), dotted
    # A stored config of an older savo holds them all at their off values.
    old = cfg.to_dict()
    old["loss"].update(automask=False, min_reproj=False, lambda_epi=0.0, lambda_ap_back=0.0, lambda_gc=0.0,
                       warp_resolution="full", ap_span_pose="composed", epi_start_step=150, epi_ramp_steps=150)
    old["model"].update(depth_uses_flow=False, pose_init_forward=0.0)
    old["data"]["flip_prob"] = 0.0
    old["optim"]["ema_decay"] = 0.0
    assert config_from_dict(old) == cfg


@pytest.mark.parametrize(
    "override",
    ["loss.automask=true", "loss.lambda_epi=0.1", "loss.min_reproj=true", "loss.lambda_ap_back=0.5", "loss.lambda_gc=0.375",
     "loss.warp_resolution=native", "loss.ap_span_pose=both", "model.depth_uses_flow=true", "model.pose_init_forward=0.01",
     "data.flip_prob=0.5", "optim.ema_decay=0.98"],
)
def test_a_removed_option_that_is_on_names_itself_and_its_last_commit(override):
    from savo.config import RETIRED_IN
    from savo.errors import SavoError

    key = override.split("=")[0]
    with pytest.raises(SavoError, match=rf"{key}=.*removed from savo.*commit {RETIRED_IN}.*docs/removed_options.md"):
        load_config("cpu", [override])


def test_the_shipped_weights_still_load_and_their_config_resolves():
    import torch

    from savo.checkpoint_io import checkpoint_config, load_model
    from savo.weights import default_checkpoint

    path = default_checkpoint()
    stored = torch.load(path, map_location="cpu", weights_only=True)["config"]
    assert "automask" in stored["loss"]  # written by a savo that had the option
    cfg = checkpoint_config({"config": stored}, path)
    assert not hasattr(cfg.loss, "automask")
    model, cfg2 = load_model(path)
    assert cfg2 == cfg and not model.training
