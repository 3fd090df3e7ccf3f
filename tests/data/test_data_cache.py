"""Flow cache: keyed on dataset, size and flow parameters; stale files never reused; savo prepare."""

import os

import numpy as np
import pytest
import torch

from data_fixtures import make_odometry, panning_frames, write_png
from savo.cli.main import main
from savo.config import load_config
from savo.data import build_dataset
from savo.data.flow import DISParams, FarnebackParams
from savo.data.flow_cache import FlowCache
from savo.data.prepare import prepare_flow_cache


def overrides(root, cache, *extra):
    return ["model.use_tc=false", "data.kind=kitti_odometry", f"data.root={root}", f"data.flow_cache={cache}",
            "data.seq_len=3", "data.height=64", "data.width=64", "data.train_sequences=['00']",
            "data.val_sequences=['01']", *extra]


def test_key_depends_on_every_parameter(tmp_path):
    base = FlowCache(tmp_path, {"kind": "k", "root": "/a"}, 64, 192, FarnebackParams())
    assert base.key == FlowCache(tmp_path, {"kind": "k", "root": "/a"}, 64, 192, FarnebackParams()).key
    others = [
        FlowCache(tmp_path, {"kind": "k", "root": "/b"}, 64, 192, FarnebackParams()),
        FlowCache(tmp_path, {"kind": "k", "root": "/a"}, 128, 192, FarnebackParams()),
        FlowCache(tmp_path, {"kind": "k", "root": "/a"}, 64, 192, FarnebackParams(winsize=21)),
        FlowCache(tmp_path, {"kind": "k", "root": "/a"}, 64, 192, DISParams()),
    ]
    assert len({base.key, *(o.key for o in others)}) == 5


def test_validation_items_hit_and_miss(tmp_path):
    root = make_odometry(tmp_path / "odo", {"00": 6, "01": 6}, poses=False)
    cache = tmp_path / "flows"
    cfg = load_config(None, overrides(root, cache))
    val = build_dataset(cfg, "val")
    first = val[0]  # miss: computed and stored
    files = sorted(val.flow_cache.dir.rglob("*.npy"))
    assert len(files) == 3 and (val.flow_cache.dir / "meta.json").is_file()
    np.testing.assert_allclose(np.load(files[0]).transpose(2, 0, 1), first["flows"][0].numpy(), atol=2e-4)
    # hit: the stored file is what the item returns
    marker = np.full((64, 64, 2), 0.125, dtype=np.float16)
    np.save(files[1], marker)
    assert torch.all(val[0]["flows"][1] == 0.125)
    # rewriting an image changes its signature: miss, recomputed from the new pixels
    img = root / "sequences" / "01" / "image_2" / "000002.png"
    write_png(img, panning_frames(6, 40, 130, seed=9)[2])
    os.utime(img, ns=(1, 1))
    assert not torch.all(val[0]["flows"][1] == 0.125)
    # another network size: another key, so nothing of the 64x64 cache is reused
    other = build_dataset(load_config(None, overrides(root, cache, "data.width=96")), "val")
    assert other.flow_cache.dir != val.flow_cache.dir


def test_augmented_training_never_uses_the_cache(tmp_path):
    root = make_odometry(tmp_path / "odo", {"00": 6, "01": 6}, poses=False)
    cfg = load_config(None, overrides(root, tmp_path / "flows"))
    train = build_dataset(cfg, "train")
    assert train.augment
    train[0]
    assert not train.flow_cache.dir.exists()


def test_prepare_fills_every_pair_once(tmp_path, capsys):
    root = make_odometry(tmp_path / "odo", {"00": 8, "01": 6}, poses=False)
    cache = tmp_path / "flows"
    cfg = load_config(None, overrides(root, cache))
    result = prepare_flow_cache(cfg, workers=2, progress=False)
    assert result.pairs == 7 + 3 and result.computed == 10  # train: pairs (0,1)..(6,7); val: one clip
    assert len(list(result.cache_dir.rglob("*.npy"))) == 10
    assert main(["prepare", *overrides(root, cache), "--workers", "1"]) == 0
    assert "10 frame pairs, 0 computed" in capsys.readouterr().out
    # validation now reads everything from the cache and matches a fresh computation
    cached = build_dataset(cfg, "val")[0]["flows"]
    fresh = build_dataset(load_config(None, overrides(root, cache, "data.flow_cache=null")), "val")[0]["flows"]
    np.testing.assert_allclose(cached.numpy(), fresh.numpy(), atol=2e-4)
    with pytest.raises(Exception, match="data.flow_cache is not set"):
        prepare_flow_cache(load_config(None, overrides(root, cache, "data.flow_cache=null")))
