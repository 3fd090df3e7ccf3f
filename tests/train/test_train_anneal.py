"""optim.anneal_fraction: the final learning-rate annealing of a run (by steps or by time)."""

from __future__ import annotations

import pytest
import torch

from savo.config import load_config
from savo.errors import ConfigError
from savo.train.checkpoint import load_checkpoint
from savo.train.optim import anneal_factor, scaled_lr
from train_helpers import read_records, train_run


def test_anneal_factor_is_flat_then_a_half_cosine_to_the_floor():
    assert [anneal_factor(p, 0.0, 0.05) for p in (0.0, 0.9, 1.0)] == [1.0, 1.0, 1.0]
    values = [anneal_factor(p / 100, 0.3, 0.05) for p in range(0, 121)]
    assert values[:71] == [1.0] * 71  # flat until 1 - fraction
    assert all(a >= b for a, b in zip(values, values[1:]))  # never rises
    assert values[85] == pytest.approx(0.525) and values[100] == pytest.approx(0.05)
    assert values[120] == pytest.approx(0.05)  # past the end: the floor, not a new cycle


def test_scaled_lr_steps_at_the_factor_and_restores_the_schedule():
    w = torch.nn.Parameter(torch.zeros(1))
    opt = torch.optim.SGD([w], lr=0.5)
    w.grad = torch.ones(1)
    with scaled_lr(opt, 0.1):
        opt.step()
    assert w.item() == pytest.approx(-0.05) and opt.param_groups[0]["lr"] == 0.5


@pytest.mark.parametrize("key", ["optim.anneal_fraction", "optim.anneal_min"])
def test_anneal_settings_outside_zero_one_are_config_errors(key):
    with pytest.raises(ConfigError, match=key.replace(".", r"\.") + r" must be a number in \[0, 1\]"):
        load_config("cpu", [f"{key}=1.5"])


def test_run_anneals_its_last_steps_and_checkpoints_the_scheduled_lr(tiny, tmp_path):
    out = tmp_path / "run"
    steps = 8
    train_run(out, tiny + ["optim.anneal_fraction=0.5", "optim.anneal_min=0.1", "optim.lr=1e-3"], steps)
    lrs = [r["lr"] for r in read_records(out) if r["step"] > 0 and "lr" in r]
    # Steps 1-4 run at progress 0/8..3/8 (< 0.5): full rate; step 8 at 7/8 of the way down.
    assert lrs[:5] == pytest.approx([1e-3] * 5)
    assert all(a > b for a, b in zip(lrs[4:], lrs[5:])), lrs
    assert lrs[-1] == pytest.approx(1e-3 * anneal_factor(7 / 8, 0.5, 0.1))
    state = load_checkpoint(out / "checkpoints" / "last.pt")
    assert state["optimizers"]["generator"]["param_groups"][0]["lr"] == pytest.approx(1e-3)
