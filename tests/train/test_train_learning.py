"""A short run on the synthetic world learns: lower training loss, better validation than
the untrained network (the step-0 validation record of the same run)."""

from __future__ import annotations

import numpy as np
import pytest

from train_helpers import read_records, train_run

# The full model at a learning rate that moves within tens of steps.
FAST = ["optim.lr=1e-3", "train.ckpt_every=1000", "train.val_batches=3", "train.image_every=0"]


def _curve(out):
    recs = read_records(out)
    losses = [r["total"] for r in recs if r["step"] > 0]
    vals = {r["step"]: r["val"] for r in recs if "val" in r}
    return losses, vals


def test_short_run_lowers_the_loss_and_the_validation_errors(tiny, tmp_path):
    steps = 48
    out = tmp_path / "run"
    train_run(out, tiny + FAST + [f"train.val_every={steps}"], steps)
    losses, vals = _curve(out)
    k = 10
    assert np.mean(losses[-k:]) < 0.85 * np.mean(losses[:k]), losses
    before, after = vals[0], vals[steps]
    # Photometric error of the held-out sequence and the error of its relative poses.
    assert after["ap"] < 0.8 * before["ap"], (before, after)
    assert after["t_err"] < 0.5 * before["t_err"], (before, after)


@pytest.mark.slow
def test_longer_run_improves_validation_depth(tiny, tmp_path):
    # Depth structure appears once the poses are about right: after ~200 steps here
    # (about 1.5 minutes on one core), abs_rel 0.48 -> ~0.3 at 300 steps.
    steps = 300
    out = tmp_path / "run"
    train_run(out, tiny + FAST + [f"train.val_every={steps}"], steps)
    losses, vals = _curve(out)
    assert np.mean(losses[-20:]) < 0.5 * np.mean(losses[:10])
    before, after = vals[0], vals[steps]
    assert after["abs_rel"] < 0.85 * before["abs_rel"], (before, after)
    assert after["a1"] > before["a1"] + 0.05, (before, after)
