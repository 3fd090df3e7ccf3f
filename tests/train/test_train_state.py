"""Checkpoint format, RNG capture/restore, the deterministic sampler, metrics log, optimisers."""

from __future__ import annotations

import json
import random

import numpy as np
import pytest
import torch

from savo.config import load_config
from savo.errors import SavoError
from savo.train.checkpoint import (
    FORMAT,
    CheckpointDir,
    load_checkpoint,
    load_weights,
    make_checkpoint,
    save_checkpoint,
)
from savo.train.logging import MetricsLog, read_metrics, truncate_metrics
from savo.train.optim import build_discriminator_optimizer, build_generator_optimizer, build_scheduler, clip_and_check
from savo.train.rng import capture_rng_state, derive_seed, restore_rng_state, seed_everything
from savo.train.sampler import EpochBatchSampler, SamplerPosition


def _draws():
    return (random.random(), random.gauss(0, 1), float(np.random.rand()), float(np.random.randn()), torch.rand(3).tolist())


def test_rng_state_roundtrip_through_weights_only_checkpoint(tmp_path):
    seed_everything(5)
    random.gauss(0, 1)  # leaves a cached gaussian in Python's state
    np.random.randn()
    state = capture_rng_state()
    expected = _draws()
    torch.save({"rng": state}, tmp_path / "s.pt")
    loaded = torch.load(tmp_path / "s.pt", weights_only=True)["rng"]
    seed_everything(99)
    restore_rng_state(loaded)
    assert _draws() == expected


def test_derive_seed_is_stable_and_sensitive():
    assert derive_seed(0, 1) == derive_seed(0, 1)
    assert len({derive_seed(0, e) for e in range(50)}) == 50
    assert derive_seed(1, 0) != derive_seed(0, 1)
    assert 0 <= derive_seed(2**40, -3) < 2**31


def test_sampler_resume_and_shards():
    s = EpochBatchSampler(num_items=23, batch_size=3, seed=7)
    assert s.batches_per_epoch == 7
    it = s.batches_from(SamplerPosition())
    first = [next(it) for _ in range(20)]
    # Epochs are permutations (without the dropped remainder) and differ from each other.
    e0 = [i for _, b in first[:7] for i in b]
    e1 = [i for _, b in first[7:14] for i in b]
    assert len(set(e0)) == 21 and e0 != e1
    # Restarting at a saved position gives exactly the rest of the stream.
    pos, _ = first[9]
    state = s.state(pos)
    again = EpochBatchSampler(23, 3, 7).batches_from(EpochBatchSampler(23, 3, 7).position_from_state(state))
    assert [next(again)[1] for _ in range(10)] == [b for _, b in first[10:20]]
    # Two ranks split each epoch into disjoint halves of the same length.
    r0 = EpochBatchSampler(24, 3, 7, rank=0, world_size=2).epoch_indices(4)
    r1 = EpochBatchSampler(24, 3, 7, rank=1, world_size=2).epoch_indices(4)
    assert len(r0) == len(r1) == 12 and set(r0) | set(r1) == set(range(24))


def test_sampler_too_little_data_is_a_user_error():
    with pytest.raises(SavoError, match="fewer than one batch"):
        EpochBatchSampler(num_items=3, batch_size=4, seed=0)


class _Net(torch.nn.Module):
    def __init__(self):
        super().__init__()
        self.a = torch.nn.Linear(3, 4)
        self.bn = torch.nn.BatchNorm1d(4)
        self.discriminator = torch.nn.Linear(4, 1)


def test_checkpoint_roundtrip_weights_only(tmp_path):
    cfg = load_config("cpu")
    net = _Net()
    opt = build_generator_optimizer([p for n, p in net.named_parameters() if not n.startswith("discriminator")], cfg.optim)
    dopt = build_discriminator_optimizer(net.discriminator.parameters(), cfg.optim)
    sched = build_scheduler(opt, cfg.optim)
    net.a(torch.randn(2, 3)).sum().backward()
    opt.step()
    sched.step()
    ckpt = make_checkpoint(
        step=12,
        config=cfg,
        model=net,
        discriminator=net.discriminator,
        optimizers={"generator": opt, "discriminator": dopt},
        schedulers={"generator": sched},
        rng=capture_rng_state(),
        data_state={"epoch": 1, "batch_in_epoch": 2},
        best_val=0.5,
    )
    path = save_checkpoint(tmp_path / "c.pt", ckpt)
    # The file itself must load with the safe loader (no pickled Python objects).
    raw = torch.load(path, weights_only=True)
    assert raw["format"] == FORMAT and raw["step"] == 12
    back = load_checkpoint(path)
    assert not any(k.startswith("discriminator.") for k in back["model"])
    assert set(back["discriminator"]) == {"weight", "bias"}
    assert back["config"] == cfg.to_dict()
    fresh = build_generator_optimizer(list(_Net().a.parameters()) + list(_Net().bn.parameters()), cfg.optim)
    fresh.load_state_dict(back["optimizers"]["generator"])
    assert fresh.state_dict()["state"][0]["exp_avg"].equal(opt.state_dict()["state"][0]["exp_avg"])


def test_load_checkpoint_errors_name_the_file(tmp_path):
    with pytest.raises(SavoError, match="no such checkpoint"):
        load_checkpoint(tmp_path / "missing.pt")
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a zip file at all")
    with pytest.raises(SavoError, match="bad.pt: corrupt"):
        load_checkpoint(bad)
    good = tmp_path / "good.pt"
    save_checkpoint(good, make_checkpoint(step=1, config=load_config("cpu"), model=_Net()))
    truncated = tmp_path / "truncated.pt"
    truncated.write_bytes(good.read_bytes()[: good.stat().st_size // 2])
    with pytest.raises(SavoError, match="truncated.pt"):
        load_checkpoint(truncated)
    other = tmp_path / "other.pt"
    torch.save({"state_dict": {}}, other)
    with pytest.raises(SavoError, match="other.pt: not a savo checkpoint"):
        load_checkpoint(other)


def test_checkpoint_dir_rotation_and_last(tmp_path):
    cfg = load_config("cpu")
    d = CheckpointDir(tmp_path / "checkpoints", keep_last=2)
    net = _Net()
    for step in (2, 4, 6):
        d.save(make_checkpoint(step=step, config=cfg, model=net))
    assert [s for s, _ in d.step_files()] == [4, 6]
    assert load_checkpoint(d.latest())["step"] == 6
    assert not list(d.root.glob(".*tmp"))


def test_load_weights_reports_missing_unexpected_and_mismatched():
    net = _Net()
    state = {k: v for k, v in net.state_dict().items() if k != "a.bias"}
    state["extra.weight"] = torch.zeros(1)
    state["bn.weight"] = torch.zeros(7)
    report = load_weights(_Net(), state)
    assert report == {"missing": ["a.bias", "bn.weight"], "unexpected": ["extra.weight"], "mismatched": ["bn.weight"]}


def test_metrics_log_appends_and_truncates(tmp_path):
    path = tmp_path / "metrics.jsonl"
    log = MetricsLog(path)
    for step in range(1, 6):
        log.write({"step": step, "total": float("nan") if step == 3 else step * 0.5})
    log.close()
    assert json.loads(path.read_text().splitlines()[2])["total"] is None  # strict JSON
    with open(path, "a") as f:
        f.write('{"step": 6, "tot')  # a line torn by a kill
    assert [r["step"] for r in read_metrics(path)] == [1, 2, 3, 4, 5]
    assert truncate_metrics(path, 3) == 3
    log = MetricsLog(path)
    log.write({"step": 4, "total": 9.0})
    log.close()
    assert [(r["step"], r["total"]) for r in read_metrics(path)][2:] == [(3, None), (4, 9.0)]


def test_optimisers_follow_the_paper():
    cfg = load_config("paper")
    w = torch.nn.Parameter(torch.zeros(2))
    opt = build_generator_optimizer([w], cfg.optim)
    assert isinstance(opt, torch.optim.Adam)
    assert opt.defaults["betas"] == (0.9, 0.99) and opt.defaults["weight_decay"] == 3e-4
    d = build_discriminator_optimizer([torch.nn.Parameter(torch.zeros(1))], cfg.optim)
    assert isinstance(d, torch.optim.SGD) and d.defaults["momentum"] == cfg.optim.disc_momentum
    sched = build_scheduler(opt, cfg.optim)
    lrs = []
    for it in range(45001):
        lrs.append(opt.param_groups[0]["lr"]) if it in (0, 14999, 15000, 30000, 45000) else None
        opt.step()
        sched.step()
    assert lrs == pytest.approx([1e-4, 1e-4, 5e-5, 2.5e-5, 1.25e-5])


def test_clip_and_check_flags_non_finite_gradients():
    a = torch.nn.Parameter(torch.ones(3))
    a.grad = torch.tensor([3.0, 4.0, 0.0])
    norm, ok = clip_and_check([a], max_norm=1.0)
    assert ok and norm == pytest.approx(5.0) and a.grad.norm().item() == pytest.approx(1.0, rel=1e-4)
    a.grad = torch.tensor([1.0, float("nan"), 0.0])
    assert clip_and_check([a], None)[1] is False
