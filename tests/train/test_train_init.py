"""--init starts a run from another run's weights; load_model gives the trained generator."""

from __future__ import annotations

import pytest
import torch

from savo.cli.main import main
from savo.errors import SavoError
from savo.train.checkpoint import load_checkpoint, load_model
from train_helpers import train_run


@pytest.fixture(scope="module")
def trained(tiny, tmp_path_factory):
    out = tmp_path_factory.mktemp("source")
    torch.set_num_threads(1)
    train_run(out, tiny + ["train.val_every=0"], 2)
    return out / "checkpoints" / "last.pt"


def test_load_model_returns_the_trained_generator_for_inference(trained):
    model, cfg = load_model(trained)
    ckpt = load_checkpoint(trained)
    assert cfg.to_dict() == ckpt["config"]
    assert not model.training and model.discriminator is None
    state = model.state_dict()
    assert set(state) == set(ckpt["model"])
    assert all(torch.equal(state[k], v) for k, v in ckpt["model"].items())
    h, w = cfg.data.height, cfg.data.width
    out, s = model.step(torch.rand(1, 3, h, w))
    out, s = model.step(torch.rand(1, 3, h, w), torch.zeros(1, 2, h, w), s)
    assert out["depth"].shape == (1, 1, h, w) and out["T"].shape == (1, 4, 4)


def test_load_model_names_a_bad_file(tmp_path):
    bad = tmp_path / "model.pt"
    bad.write_bytes(b"\x00" * 64)
    with pytest.raises(SavoError, match="model.pt"):
        load_model(bad)


def test_init_copies_the_weights_and_reports_the_mismatch(trained, tiny, tmp_path, capsys):
    out = tmp_path / "finetune"
    # A model without the mask decoder: its weights in the source are "unexpected".
    argv = ["train", "--config", "cpu", *tiny, "model.use_mask=false", "--out", str(out), "--max-steps", "0"]
    assert main(argv + ["--init", str(trained)]) == 0
    err = capsys.readouterr().err
    assert f"initialised the model from {trained} (step 2)" in err and "unexpected: pose_net." in err
    source = load_checkpoint(trained)["model"]
    start = load_checkpoint(out / "checkpoints" / "last.pt")
    assert start["step"] == 0 and start["config"]["model"]["use_mask"] is False
    assert start["model"] and all(torch.equal(v, source[k]) for k, v in start["model"].items())


def test_init_from_a_missing_file_is_a_user_error(tiny, tmp_path, capsys):
    argv = ["train", "--config", "cpu", *tiny, "--out", str(tmp_path / "x"), "--max-steps", "1"]
    assert main(argv + ["--init", str(tmp_path / "nope.pt")]) == 2
    assert "nope.pt: no such checkpoint file" in capsys.readouterr().err


def test_init_from_another_rotation_gain_keeps_the_predicted_rotations(trained, tiny, tmp_path, capsys):
    # The tiny source trains with the CPU preset's gain 5; a gain-1 run started from it
    # rescales the rotation head, so the same input gives the same pose.
    out = tmp_path / "gain1"
    argv = ["train", "--config", "cpu", *tiny, "model.pose_rotation_gain=1", "--out", str(out), "--max-steps", "0"]
    assert main(argv + ["--init", str(trained)]) == 0
    assert "its rotation head is rescaled by 5/1" in capsys.readouterr().err
    source, _ = load_model(trained)
    started, _ = load_model(out / "checkpoints" / "last.pt")
    h, w = 64, 96
    frames = [torch.rand(1, 3, h, w) for _ in range(2)]
    flow = 0.01 * torch.randn(1, 2, h, w)
    with torch.no_grad():
        poses = []
        for model in (source, started):
            _, s = model.step(frames[0])
            out_b, _ = model.step(frames[1], flow, s)
            poses.append(out_b["pose_vec"])
    torch.testing.assert_close(poses[1], poses[0])


def test_init_under_another_depth_range_says_the_depths_change(trained, tiny, tmp_path, capsys):
    # The tiny source has the CPU preset's range 0.01..100; a run with 0.1..100 maps the
    # same sigmoid outputs to other depths, and the log says how to keep them.
    out = tmp_path / "range"
    argv = ["train", "--config", "cpu", *tiny, "model.min_depth=0.1", "model.depth_init=null", "--out", str(out), "--max-steps", "0"]
    assert main(argv + ["--init", str(trained)]) == 0
    err = capsys.readouterr().err
    assert "trained with model.min_depth=0.01 model.max_depth=100" in err and "pass model.min_depth=0.01" in err
    same = tmp_path / "same"
    argv = ["train", "--config", "cpu", *tiny, "--out", str(same), "--max-steps", "0"]
    assert main(argv + ["--init", str(trained)]) == 0
    assert "predict other depths" not in capsys.readouterr().err
