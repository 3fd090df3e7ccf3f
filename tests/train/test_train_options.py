"""Training options: bf16 autocast on the CPU, fp16 refused without CUDA, the LR schedule,
channels_last, and the checks that run before any step."""

from __future__ import annotations

import math

import pytest
import torch

from savo.cli.main import main
from train_helpers import train_run, training_records


def test_bf16_channels_last_run_and_the_lr_schedule(tiny, tmp_path):
    out = tmp_path / "bf16"
    extra = ["train.amp=bf16", "train.channels_last=true", "optim.lr_step=2", "optim.lr_gamma=0.5", "train.val_every=0"]
    train_run(out, tiny + extra, 3)
    recs = training_records(out)
    assert all(math.isfinite(r["total"]) and not r.get("skipped") for r in recs.values())
    lr = 2e-4  # tiny's optim.lr
    assert [recs[s]["lr"] for s in (1, 2, 3)] == pytest.approx([lr, lr, lr / 2])
    assert [recs[s]["lr_d"] for s in (1, 2, 3)] == pytest.approx([1e-4, 1e-4, 5e-5])  # disc_lr, same schedule


@pytest.mark.skipif(torch.cuda.is_available(), reason="checks the error shown without CUDA")
def test_fp16_and_cuda_need_a_gpu(tiny, tmp_path, capsys):
    argv = ["train", "--config", "cpu", *tiny]
    assert main(argv + ["train.amp=fp16", "--max-steps", "1", "--out", str(tmp_path / "a")]) == 2
    assert "train.amp=fp16 needs a CUDA device" in capsys.readouterr().err
    assert main(argv + ["--max-steps", "1", "--device", "cuda", "--out", str(tmp_path / "b")]) == 2
    assert "CUDA is not available" in capsys.readouterr().err


def test_broken_dataset_fails_before_training(tiny, tmp_path, capsys):
    # A world whose depth map of one frame is missing: check-data's list of problems, no step run.
    import shutil

    from savo.config import load_config
    from savo.data.synthetic import ensure_synthetic_world

    world = tmp_path / "world"
    shutil.copytree(ensure_synthetic_world(load_config("cpu", tiny), progress=False), world)
    victim = sorted((world / "sequences" / "00" / "depth").glob("*.png"))[5]
    victim.unlink()
    out = tmp_path / "run"
    assert main(["train", "--config", "cpu", *tiny, f"data.root={world}", "--out", str(out), "--max-steps", "1"]) == 2
    err = capsys.readouterr().err
    assert "savo: error:" in err and victim.name in err
    assert not (out / "checkpoints").exists()


def test_long_span_appearance_trains_and_validates(tiny, tmp_path):
    # With loss.lambda_ap_span the loss warps the long pairs itself; validation (which
    # reports the consecutive terms only) leaves the term out.
    out = tmp_path / "span"
    train_run(out, tiny + ["loss.lambda_ap_span=0.5", "train.val_every=2"], 2)
    recs = training_records(out)
    assert all(r["ap_span"] > 0 and math.isfinite(r["total"]) and not r.get("skipped") for r in recs.values())
    assert recs[2]["total"] > 0.5 * recs[2]["ap_span"] and math.isfinite(recs[2]["val"]["ap"])


def test_smooth_motion_prior_trains_and_stays_out_of_validation(tiny, tmp_path):
    out = tmp_path / "accel"
    train_run(out, tiny + ["loss.lambda_accel=0.1", "loss.accel_warmup_steps=0", "train.val_every=2"], 2)
    recs = training_records(out)
    assert all(r["accel"] > 0 and math.isfinite(r["total"]) and not r.get("skipped") for r in recs.values())
    assert math.isfinite(recs[2]["val"]["ap"]) and "accel" not in recs[2]["val"]
