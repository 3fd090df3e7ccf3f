"""Cityscapes snippets: grouping into sequences, bonnet crop, intrinsics from camera JSON."""

import pytest

from data_fixtures import make_cityscapes
from savo.config import load_config
from savo.data import build_dataset
from savo.errors import DataError


def cfg_for(root, *overrides):
    return load_config(None, ["model.use_tc=false", "data.kind=cityscapes", f"data.root={root}", "data.seq_len=4",
                              "data.height=64", "data.width=128", "data.augment=false", *overrides])


@pytest.fixture
def cs_root(tmp_path):
    root = tmp_path / "cs"
    make_cityscapes(root, "train", "aachen", {0: range(0, 8), 1: range(20, 28)})
    make_cityscapes(root, "train", "bremen", {3: range(100, 106)})
    make_cityscapes(root, "val", "lindau", {0: range(0, 6)})
    return root


def test_snippets_are_sequences_and_K_survives_the_bottom_crop(cs_root):
    ds = build_dataset(cfg_for(cs_root), "train", with_flow=False)
    assert ds.sequences == ["train/aachen/aachen_000000", "train/aachen/aachen_000001", "train/bremen/bremen_000003"]
    assert ds.frame_ids("train/aachen/aachen_000001").tolist() == list(range(20, 28))
    assert len(ds) == 4 + 4 + 2  # 8, 8 and 6 frames; clips of 4 with a predecessor
    assert ds.load_image("train/bremen/bremen_000003", 100).shape == (48, 128, 3)  # top 75% of 64 rows
    item = ds[0]
    assert item["images"].shape == (4, 3, 64, 128)
    # native 128x48 crop -> 128x64: K is the camera JSON's, resized; the bottom crop changes nothing
    fx, fy, u0, v0 = 2262.52 / 16, 2265.30 / 16, 1096.98 / 16, 513.137 / 16
    K = item["K"].double()
    assert K[0, 0].item() == pytest.approx(fx, rel=1e-5)
    assert K[1, 1].item() == pytest.approx(fy * 64 / 48, rel=1e-5)
    assert K[1, 2].item() == pytest.approx((v0 + 0.5) * 64 / 48 - 0.5, rel=1e-5)
    assert K[0, 2].item() == pytest.approx(u0, rel=1e-5)
    val = build_dataset(cfg_for(cs_root), "val")
    assert val.sequences == ["val/lindau/lindau_000000"]


def test_split_entries_and_missing_camera(cs_root):
    ds = build_dataset(cfg_for(cs_root, "data.train_sequences=['train/bremen', 'val']"), "train")
    assert ds.sequences == ["train/bremen/bremen_000003", "val/lindau/lindau_000000"]
    with pytest.raises(DataError, match="train/paris"):
        build_dataset(cfg_for(cs_root, "data.train_sequences=['train/paris']"), "train")
    for p in (cs_root / "camera" / "val" / "lindau").iterdir():
        p.unlink()
    ds = build_dataset(cfg_for(cs_root), "val")
    with pytest.raises(DataError, match="camera file not found"):
        ds[0]
