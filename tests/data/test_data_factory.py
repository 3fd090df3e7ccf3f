"""build_dataset errors, and the synthetic world rendered once, atomically, into the cache."""

import pytest
import torch

from data_fixtures import make_odometry
from savo.config import load_config
from savo.data import build_dataset
from savo.data.synthetic import ensure_synthetic_world, synthetic_world_dir
from savo.errors import ConfigError, DataError


def test_unknown_kind_and_missing_root():
    cfg = load_config(None, ["model.use_tc=false"])
    cfg.data.kind = "kitti_stereo"
    with pytest.raises(ConfigError, match="kitti_raw, kitti_odometry, cityscapes, folder, video"):
        build_dataset(cfg, "train")
    with pytest.raises(ConfigError, match="data.root is not set"):
        build_dataset(load_config(None, ["model.use_tc=false", "data.kind=folder"]), "train")


def test_split_without_clips_is_a_data_error(tmp_path):
    root = make_odometry(tmp_path / "odo", {"00": 4}, poses=False)
    cfg = load_config(None, ["model.use_tc=false", "data.kind=kitti_odometry", f"data.root={root}",
                             "data.train_sequences=['00']", "data.seq_len=5"])
    with pytest.raises(DataError, match="no clip"):
        build_dataset(cfg, "train")
    assert len(build_dataset(cfg, "train", allow_empty=True)) == 0


def _renderer(calls):
    def render(out_dir, sequences, frames, height, width, seed, **kw):
        calls.append(out_dir)
        make_odometry(out_dir, {f"{i:02d}": frames for i in range(sequences)}, hw=(height, width), depth=True)
    return render


def test_synthetic_world_renders_once_and_atomically(tmp_path):
    cfg = load_config(None, ["model.use_tc=false", f"data.cache_dir={tmp_path}", "data.synth.sequences=3",
                             "data.synth.frames=6", "data.seq_len=3", "data.height=64", "data.width=64"])
    calls = []

    def broken(out_dir, **kw):
        (out_dir / "sequences").mkdir()
        raise KeyboardInterrupt  # a render killed half-way

    with pytest.raises(KeyboardInterrupt):
        ensure_synthetic_world(cfg, progress=False, render=broken)
    assert list(tmp_path.iterdir()) == []  # no half world left behind
    root = ensure_synthetic_world(cfg, progress=False, render=_renderer(calls))
    assert root == synthetic_world_dir(cfg) and root.parent == tmp_path and root.name.startswith("synth-")
    assert ensure_synthetic_world(cfg, progress=False, render=_renderer(calls)) == root and len(calls) == 1
    cfg2 = load_config(None, ["model.use_tc=false", f"data.cache_dir={tmp_path}", "data.synth.seed=1"])
    assert synthetic_world_dir(cfg2) != root
    # read through the odometry layout plus depth; the last sequence is held out
    train, val = build_dataset(cfg, "train"), build_dataset(cfg, "val")
    assert train.sequences == ["00", "01"] and val.sequences == ["02"]
    item = val[0]
    assert item["depth_gt"].shape == (3, 1, 64, 64) and item["poses_gt"].shape == (3, 4, 4)
    assert torch.all(item["depth_gt"][0, 0, 0] == 0)  # the fixture's top row holds no depth
    assert item["depth_gt"][:, 0, 32, 32].tolist() == [6.0, 7.0, 8.0]  # frames 1-3: 5 m + frame id
