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


#: The cpu preset's own long-span and smooth-motion weights off: the runs below differ from
#: this base in one weight only (its no-sideslip prior stays on in all of them).
PRIORS_OFF = ["loss.lambda_ap_span=0", "loss.lambda_accel=0", "train.val_every=2"]


@pytest.fixture(scope="module")
def base_run(tiny, tmp_path_factory):
    """Two steps with both terms off: at step 1 the same weights, batch and forward as any
    run below, so the totals differ by the added term alone."""
    out = tmp_path_factory.mktemp("base")
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        train_run(out, tiny + PRIORS_OFF, 2)
    finally:
        torch.set_num_threads(before)
    return out


def _validation(out, overrides) -> dict[str, float]:
    """savo's validation of a run's last checkpoint on the validation clips, under the
    config ``overrides`` (the run's own config otherwise)."""
    from savo.checkpoint_io import load_model
    from savo.config import load_config
    from savo.data.factory import build_dataset
    from savo.train.loader import val_batches
    from savo.train.validate import validate

    model, _ = load_model(out / "checkpoints" / "last.pt")
    cfg = load_config(out / "config.yaml", overrides)
    clips = build_dataset(cfg, split="val")
    indices = list(range(min(len(clips), cfg.optim.batch_size)))
    return validate(model, list(val_batches(clips, indices, cfg.optim.batch_size, 0, torch.device("cpu"), 0)), cfg)


def _added_term(base, run, term: str, weight: float) -> None:
    """The run's step 1 is the base's plus ``weight`` x the term (and its gradient)."""
    b, r = training_records(base)[1], training_records(run)[1]
    assert r[term] > 0 and not r.get("skipped")
    assert b[term] == 0.0  # a term that is off is not computed
    # float32 totals about 0.2 (an ulp is 1.5e-8): 1e-6 absolute leaves room for the order of
    # the summation and is 3 % of the smallest term added here (0.1 x accel 3.6e-4).
    assert r["total"] - b["total"] == pytest.approx(weight * r[term], abs=1e-6), (b["total"], r["total"], r[term])
    assert r["grad_norm"] != pytest.approx(b["grad_norm"], rel=1e-3)  # its gradient reaches the networks


def test_long_span_appearance_trains_and_validates(tiny, tmp_path, base_run):
    """With loss.lambda_ap_span the loss warps the long pairs itself and adds them with
    their weight; validation (the consecutive terms only) leaves the term out: the same
    checkpoint validates to the same values with the weight on or off."""
    out = tmp_path / "span"
    train_run(out, tiny + PRIORS_OFF + ["loss.lambda_ap_span=0.5"], 2)
    _added_term(base_run, out, "ap_span", 0.5)
    recs = training_records(out)
    assert math.isfinite(recs[2]["val"]["ap"]) and "ap_span" not in recs[2]["val"]
    on, off = _validation(out, ["loss.lambda_ap_span=0.5"]), _validation(out, ["loss.lambda_ap_span=0"])
    assert on == off and math.isfinite(on["ap"]), (on, off)


def test_smooth_motion_prior_trains_and_stays_out_of_validation(tiny, tmp_path, base_run):
    out = tmp_path / "accel"
    train_run(out, tiny + PRIORS_OFF + ["loss.lambda_accel=0.1", "loss.accel_warmup_steps=0"], 2)
    _added_term(base_run, out, "accel", 0.1)
    recs = training_records(out)
    assert all(math.isfinite(r["total"]) and not r.get("skipped") for r in recs.values())
    assert math.isfinite(recs[2]["val"]["ap"]) and "accel" not in recs[2]["val"]
    on, off = _validation(out, ["loss.lambda_accel=0.1"]), _validation(out, ["loss.lambda_accel=0"])
    assert on == off and math.isfinite(on["ap"]), (on, off)
