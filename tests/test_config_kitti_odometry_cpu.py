"""The ``kitti_odometry_cpu`` preset: the CPU preset on real KITTI odometry (grey camera 0)."""

from __future__ import annotations

import json
from dataclasses import replace

from savo.cli.main import main
from savo.config import load_config

TINY = [
    "model.encoder_channels=[8,8,16,16,16,16]",
    "model.code_dim=16",
    "model.lstm_hidden=16",
    "data.num_workers=0",
    "train.val_every=2",
    "train.val_batches=1",
]


def test_preset_is_the_cpu_preset_on_kitti_odometry():
    cfg, cpu = load_config("kitti_odometry_cpu"), load_config("cpu")
    assert cfg.data.kind == "kitti_odometry" and cfg.data.camera == "image_0"
    assert cfg.train.max_minutes == 10
    assert cfg.model == cpu.model and cfg.optim == cpu.optim
    # The same losses, without the no-sideslip prior (a car camera ahead of its axle breaks it in turns).
    assert cpu.loss.lambda_slip > 0 and cfg.loss.lambda_slip == 0
    assert replace(cfg.loss, lambda_slip=cpu.loss.lambda_slip) == cpu.loss
    assert (cfg.data.height, cfg.data.width, cfg.data.seq_len) == (cpu.data.height, cpu.data.width, cpu.data.seq_len)


def test_check_data_loads_the_real_sequences(kitti_data, capsys):
    root = kitti_data / "kitti_odometry"
    # The standard split: 06 and 07 are the training sequences present (09-10 are not there).
    assert main(["check-data", "--config", "kitti_odometry_cpu", f"data.root={root}"]) == 0
    out = capsys.readouterr().out
    assert "train: 2 sequences, 211 frames" in out and "no problems found" in out
    assert main(["check-data", "--config", "kitti_odometry_cpu", f"data.root={root}",
                 "data.train_sequences=[07]", "data.val_sequences=[06]"]) == 0
    out = capsys.readouterr().out
    assert "train: 1 sequences, 160 frames" in out and "val: 1 sequences, 51 frames" in out


def test_two_training_steps_on_seq_07(kitti_data, tmp_path, capsys):
    import torch

    from savo.data.factory import build_dataset

    overrides = [f"data.root={kitti_data / 'kitti_odometry'}", "data.train_sequences=[07]", "data.val_sequences=[06]", *TINY]
    cfg = load_config("kitti_odometry_cpu", overrides)
    clip = build_dataset(cfg, "train", augment=False)[0]
    assert clip["images"].shape == (cfg.data.seq_len, 3, cfg.data.height, cfg.data.width)
    assert torch.equal(clip["images"][:, 0], clip["images"][:, 2])  # grey camera, replicated
    assert clip["poses_gt"].shape == (cfg.data.seq_len, 4, 4)

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        rc = main(["train", "--config", "kitti_odometry_cpu", *overrides, "--max-steps", "2", "--out", str(tmp_path / "run")])
    finally:
        torch.set_num_threads(threads)
    assert rc == 0, capsys.readouterr().err
    records = [json.loads(line) for line in (tmp_path / "run" / "metrics.jsonl").read_text().splitlines()]
    assert [r["step"] for r in records if "total" in r] == [1, 2]
    val = records[-1]["val"]
    assert {"ap", "t_err", "r_err_deg"} <= set(val)  # seq 06 has poses: validation pose errors
    assert (tmp_path / "run" / "checkpoints" / "last.pt").is_file()
