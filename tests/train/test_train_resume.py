"""Resume gives exactly the run that was not interrupted: after a clean stop and after SIGKILL."""

from __future__ import annotations

import os
import signal
import subprocess
import time
from pathlib import Path

import pytest
import torch

from savo.train.checkpoint import CheckpointDir, load_checkpoint
from train_helpers import assert_records_close, read_records, savo_command, subprocess_env, train_run, training_records

STEPS = 8


@pytest.fixture(scope="module")
def reference(tiny, tmp_path_factory) -> Path:
    """An uninterrupted run of STEPS steps."""
    out = tmp_path_factory.mktemp("reference")
    torch.set_num_threads(1)
    train_run(out, tiny, STEPS)
    return out


def test_reference_run_writes_the_run_folder(reference, tiny):
    recs = training_records(reference)
    assert sorted(recs) == list(range(1, STEPS + 1))
    for key in ("total", "ap", "pho", "ssim", "mask_reg", "smooth", "tc", "gan_g", "gan_d", "lr", "grad_norm"):
        assert isinstance(recs[1][key], float), key
    assert "val" in recs[4] and "abs_rel" in recs[4]["val"] and "t_err" in recs[4]["val"]
    assert read_records(reference)[0]["step"] == 0 and "val" in read_records(reference)[0]
    ckdir = CheckpointDir(reference / "checkpoints")
    assert [s for s, _ in ckdir.step_files()] == [6, 8]  # keep_last=2
    assert load_checkpoint(ckdir.last)["step"] == STEPS
    assert ckdir.best.is_file() and (reference / "config.yaml").is_file()
    assert (reference / "checkpoints" / "config.yaml").is_file()
    assert list((reference / "tb").glob("events.out.tfevents.*"))
    # Loads with the safe loader alone, as the format promises.
    raw = torch.load(ckdir.last, map_location="cpu", weights_only=True)
    assert raw["format"] == "savo-checkpoint/1" and raw["data_state"]["epoch"] == 0


def test_resume_after_clean_stop_repeats_the_losses(reference, tiny, tmp_path):
    out = tmp_path / "run"
    # Resuming also switches from in-process loading to a worker process: the batches must not change.
    train_run(out, tiny, 3)
    train_run(out, ["data.num_workers=1"], 6, resume=True)
    ref, got = training_records(reference), training_records(out)
    assert sorted(got) == list(range(1, 7))
    for step in range(1, 7):
        assert_records_close(got[step], ref[step], where=f"step {step}")


def test_resume_after_sigkill_redoes_the_lost_steps(reference, tiny, tmp_path):
    out = tmp_path / "killed"
    cmd = savo_command() + ["train", "--config", "cpu", *tiny, "--out", str(out), "--max-steps", str(STEPS)]
    proc = subprocess.Popen(cmd, env=subprocess_env(), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    ckdir = CheckpointDir(out / "checkpoints")
    metrics = out / "metrics.jsonl"
    deadline = time.monotonic() + 120
    try:
        # Kill once a checkpoint exists and the run has gone past it.
        while time.monotonic() < deadline and proc.poll() is None:
            files = ckdir.step_files()
            done = max((r["step"] for r in read_records(out)), default=0) if metrics.exists() else 0
            if files and done > files[-1][0]:
                break
            time.sleep(0.05)
        assert proc.poll() is None, f"run ended before it could be killed: {proc.stderr.read().decode()[-2000:]}"
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    killed_at = load_checkpoint(ckdir.latest())["step"]
    assert killed_at < STEPS
    resumed = subprocess.run(
        savo_command() + ["train", "--out", str(out), "--max-steps", str(STEPS), "--resume"],
        env=subprocess_env(),
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert resumed.returncode == 0, resumed.stderr[-3000:]
    assert f"resumed from {ckdir.last} at step {killed_at}" in resumed.stderr
    ref, got = training_records(reference), training_records(out)  # also asserts no duplicate step
    assert sorted(got) == list(range(1, STEPS + 1))
    for step in range(1, STEPS + 1):
        assert_records_close(got[step], ref[step], where=f"step {step}")


def test_fresh_run_refuses_a_folder_with_checkpoints(reference, tiny):
    from savo.cli.main import main

    assert main(["train", "--config", "cpu", *tiny, "--out", str(reference), "--max-steps", "1"]) == 2


def test_resume_without_checkpoint_is_a_user_error(tmp_path, capsys):
    from savo.cli.main import main

    assert main(["train", "--out", str(tmp_path / "empty"), "--resume"]) == 2
    assert "nothing to resume" in capsys.readouterr().err
