"""Helpers of the trainer tests (the fixtures are in conftest.py)."""

from __future__ import annotations

import json
import math
import os
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]


def tiny_overrides(cache_dir: Path) -> list[str]:
    """The full model (codes, LSTM, pose codes, mask, GAN, TC span 2) at 64x96, clips of 3."""
    return [
        "model.use_gan=true",  # the cpu preset has it off; the trainer tests cover it
        "data.kind=synthetic",
        f"data.cache_dir={cache_dir}",
        "data.synth.sequences=3",
        "data.synth.frames=24",
        "data.synth.val_sequences=1",
        "data.height=64",
        "data.width=96",
        "data.seq_len=3",
        "loss.tc_spans=[2]",
        "loss.tc_window=2",
        "loss.lambda_smo=0.001",
        "optim.lr_step=1000",
        "model.encoder_channels=[8,8,16,16,16,16]",
        "model.code_dim=16",
        "model.lstm_hidden=16",
        "optim.batch_size=2",
        "optim.lr=2e-4",
        "data.num_workers=0",
        "train.deterministic=true",
        "train.ckpt_every=2",
        "train.keep_last=2",
        "train.val_every=4",
        "train.val_batches=1",
        "train.image_every=4",
        "train.log_every=1",
        # The annealing follows the planned length (optim.max_steps), which the resume tests
        # change on purpose to stop a run early; test_train_anneal.py covers it.
        "optim.anneal_fraction=0",
    ]


def subprocess_env() -> dict[str, str]:
    env = dict(os.environ)
    env["OMP_NUM_THREADS"] = "1"
    env["PYTHONPATH"] = str(REPO / "src") + os.pathsep + env.get("PYTHONPATH", "")
    return env


def savo_command() -> list[str]:
    return [sys.executable, "-m", "savo.cli.main"]


def train_run(out: Path, overrides: list[str], max_steps: int, resume: bool = False, **kwargs):
    from savo.train.trainer import TrainOptions, train

    return train(
        TrainOptions(
            out=out,
            config=None if resume else "cpu",
            overrides=list(overrides) if not resume else [],
            max_steps=max_steps,
            resume=resume,
            progress=False,
            **kwargs,
        )
    )


# Values of a metrics record that are not results of the computation.
CLOCK_KEYS = {"time", "step_time", "data_time"}


def read_records(out: Path) -> list[dict]:
    return [json.loads(line) for line in (Path(out) / "metrics.jsonl").read_text().splitlines() if line.strip()]


def training_records(out: Path) -> dict[int, dict]:
    """step -> record of every training step (the step-0 validation record left out)."""
    recs = [r for r in read_records(out) if r["step"] > 0]
    steps = [r["step"] for r in recs]
    assert len(steps) == len(set(steps)), f"duplicate steps in metrics.jsonl: {steps}"
    return {r["step"]: {k: v for k, v in r.items() if k not in CLOCK_KEYS} for r in recs}


def assert_records_close(a: dict, b: dict, rel: float = 1e-6, where: str = "") -> None:
    assert set(a) == set(b), f"{where}: keys differ: {set(a) ^ set(b)}"
    for k in a:
        va, vb = a[k], b[k]
        if isinstance(va, dict):
            assert_records_close(va, vb, rel, f"{where}.{k}")
        elif isinstance(va, float) and isinstance(vb, float):
            assert math.isclose(va, vb, rel_tol=rel, abs_tol=1e-9), f"{where}.{k}: {va} != {vb}"
        else:
            assert va == vb, f"{where}.{k}: {va!r} != {vb!r}"
