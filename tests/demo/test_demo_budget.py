"""The time budget savo demo relies on: ``train.max_minutes`` stops a run early, with a
checkpoint, and the demo's training budget leaves room for the phases after training."""

from __future__ import annotations

import pytest

from savo.demo.pipeline import _train_budget_s

TINY = [
    "data.kind=synthetic",
    "data.synth.sequences=2",
    "data.synth.frames=12",
    "data.synth.val_sequences=1",
    "data.height=64",
    "data.width=96",
    "data.seq_len=3",
    "data.num_workers=0",
    "loss.tc_spans=[2]",
    "model.encoder_channels=[8,8,16,16,16,16]",
    "model.code_dim=16",
    "model.lstm_hidden=16",
    "train.val_every=0",
    "train.ckpt_every=1000",
]


def test_max_minutes_stops_training_and_saves_the_checkpoint(tmp_path):
    import torch

    from savo.train.checkpoint import load_checkpoint
    from savo.train.logging import read_metrics
    from savo.train.trainer import TrainOptions, train

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        # A limit of ~6 ms: the first step already reaches it, long before max_steps.
        result = train(
            TrainOptions(
                out=tmp_path / "run",
                config="cpu",
                overrides=TINY + [f"data.cache_dir={tmp_path / 'cache'}", "train.max_minutes=0.0001"],
                max_steps=50,
                progress=False,
            )
        )
    finally:
        torch.set_num_threads(threads)
    assert 1 <= result.step < 50
    assert load_checkpoint(tmp_path / "run" / "checkpoints" / "last.pt")["step"] == result.step
    assert [r["step"] for r in read_metrics(tmp_path / "run" / "metrics.jsonl")] == list(range(1, result.step + 1))


def test_training_budget_leaves_room_for_evaluation_and_report():
    # 10 min budget, 60 s spent, evaluation measured at 30 s, trainer start-up 5 s:
    # training gets 600 - 60 - 33 - 5 - (10 + 18) = 474 s.
    assert _train_budget_s(600.0, 60.0, 30.0, 5.0) == pytest.approx(474.0)
    assert _train_budget_s(60.0, 50.0, 30.0, 5.0) < 0  # nothing left: the demo still trains one step
