"""KITTI odometry loader (real sample and fixtures), item contract, splits and determinism."""

import numpy as np
import pytest
import torch

from data_fixtures import make_odometry, write_png
from savo.config import load_config
from savo.data import build_dataset
from savo.data.kitti_odometry import KittiOdometryDataset
from savo.errors import ConfigError, DataError


def cfg_for(root, *overrides):
    return load_config(None, ["model.use_tc=false", "data.kind=kitti_odometry", f"data.root={root}", *overrides])


def test_real_kitti_sample_loads_with_K_resized(kitti_data):
    root = kitti_data / "kitti_odometry"
    cfg = cfg_for(root, "data.camera=image_0", "data.train_sequences=['06']", "data.augment=false",
                  "data.height=128", "data.width=416", "data.seq_len=15")
    ds = build_dataset(cfg, "train", with_flow=True)
    assert ds.sequences == ["06"]
    assert len(ds) == 51 - 15  # frames 0-50; clips start at 1 (frame 0 is the first predecessor)
    item = ds[0]
    assert item["images"].shape == (15, 3, 128, 416) and item["images"].dtype == torch.float32
    assert 0.0 <= item["images"].min() and item["images"].max() <= 1.0
    assert item["flows"].shape == (15, 2, 128, 416)
    assert item["frame_ids"].tolist() == list(range(1, 16))
    # K of P0 (fx 707.0912, cx 601.8873, cy 183.1104) resized from 1226x370
    K = item["K"].double()
    assert K[0, 0].item() == pytest.approx(707.0912 * 416 / 1226, rel=1e-5)
    assert K[1, 1].item() == pytest.approx(707.0912 * 128 / 370, rel=1e-5)
    assert K[0, 2].item() == pytest.approx((601.8873 + 0.5) * 416 / 1226 - 0.5, rel=1e-5)
    assert K[1, 2].item() == pytest.approx((183.1104 + 0.5) * 128 / 370 - 0.5, rel=1e-5)
    # the car drives forward: GT poses present, z grows; flow expands away from the centre
    assert item["poses_gt"].shape == (15, 4, 4)
    assert item["poses_gt"][-1, 2, 3] > item["poses_gt"][0, 2, 3] + 5.0
    u = item["flows"][:, 0]
    assert u[:, 20:108, :120].mean() < 0 < u[:, 20:108, -120:].mean()
    # the same frames come back as grey replicated to RGB
    assert torch.equal(item["images"][:, 0], item["images"][:, 1])


def test_item_contract_and_augmentation_consistency(tmp_path):
    root = make_odometry(tmp_path / "odo", {"00": 12, "01": 9}, camera="image_2")
    cfg = cfg_for(root, "data.seq_len=4", "data.height=64", "data.width=192", "data.train_sequences=['00', '01']")
    ds = build_dataset(cfg, "train", with_flow=True)
    assert ds.augment and ds.has_poses
    # 12 frames: starts 1..8; 9 frames: starts 1..5
    assert len(ds) == 8 + 5
    item = ds[(3, 0)]
    assert item["sequence"] == "00" and item["frame_ids"].tolist() == [4, 5, 6, 7]
    assert item["images"].shape == (4, 3, 64, 192) and item["flows"].shape == (4, 2, 64, 192)
    assert item["K"].shape == (3, 3) and item["poses_gt"].shape == (4, 4, 4)
    # the fixture camera pans: content moves 2 native px left a frame = 2*192/130 px at 64x192
    # (times the zoom); every flow of the clip, including flows[0] from the predecessor, sees it.
    zoom = ds.augment_params(3, 0).zoom
    med = item["flows"][:, 0, 10:-10, 20:-20].flatten(1).median(1).values * 192
    np.testing.assert_allclose(med.numpy(), -2 * 192 / 130 * zoom, atol=0.35)
    # deterministic per (index, epoch); another epoch draws another augmentation
    again = ds[(3, 0)]
    for k in ("images", "flows", "K", "poses_gt"):
        assert torch.equal(item[k], again[k])
    other = ds[(3, 1)]
    assert not torch.equal(item["images"], other["images"])
    ds.set_epoch(1)
    assert torch.equal(ds[3]["images"], other["images"])
    # without flow the key is absent; validation is never augmented
    assert "flows" not in build_dataset(cfg, "train", with_flow=False)[0]


def test_identical_frames_get_identical_augmentation(tmp_path):
    root = make_odometry(tmp_path / "odo", {"00": 8}, camera="image_2", poses=False)
    img = np.random.default_rng(5).integers(0, 255, (40, 130, 3), dtype=np.uint8)
    for i in range(8):
        write_png(root / "sequences" / "00" / "image_2" / f"{i:06d}.png", img)
    cfg = cfg_for(root, "data.seq_len=5", "data.height=64", "data.width=192", "data.train_sequences=['00']",
                  "data.rotation_deg=5", "data.color_jitter=0.3")
    ds = build_dataset(cfg, "train")
    for index in range(len(ds)):
        item = ds[index]
        assert all(torch.equal(item["images"][0], item["images"][t]) for t in range(5))
        assert all(torch.equal(item["flows"][0], item["flows"][t]) for t in range(5))
        assert item["flows"].abs().mean() < 1e-3
        assert "poses_gt" not in item


def test_default_split_and_missing_sequences(tmp_path):
    root = make_odometry(tmp_path / "odo", {"03": 6, "09": 6, "12": 6})
    cfg = cfg_for(root, "data.seq_len=3", "data.height=64", "data.width=64")
    train, val = build_dataset(cfg, "train"), build_dataset(cfg, "val")
    assert train.sequences == ["03"] and val.sequences == ["09"]
    assert "00" in train.missing_sequences
    with pytest.raises(DataError, match="07"):
        build_dataset(cfg_for(root, "data.train_sequences=['03', '07']"), "train")
    with pytest.raises(ConfigError, match="data.root"):
        build_dataset(load_config(None, ["model.use_tc=false", "data.kind=kitti_odometry"]), "train")
    with pytest.raises(ConfigError, match="image_0"):
        KittiOdometryDataset(cfg_for(root, "data.camera=left").data, "train")


def test_frame_step_and_clip_stride(tmp_path):
    root = make_odometry(tmp_path / "odo", {"00": 20}, poses=False)
    cfg = cfg_for(root, "data.seq_len=3", "data.height=64", "data.width=64", "data.frame_step=2",
                  "data.clip_stride=4", "data.train_sequences=['00']", "data.augment=false")
    ds = build_dataset(cfg, "train", with_flow=False)
    starts = [ds.clip(i)[1][0] for i in range(len(ds))]
    assert starts == [2, 6, 10, 14]  # needs a predecessor 2 frames back and a+4 <= 19
    seq, ids, prev = ds.clip(1)
    assert ids == [6, 8, 10] and prev == 4
    # a clip with no predecessor allowed starts at 0 and has zero first flow
    ds0 = KittiOdometryDataset(cfg.data, "train", with_flow=True, require_predecessor=False)
    assert ds0.clip(0)[1] == [0, 2, 4] and ds0.clip(0)[2] is None
    item = ds0[0]
    assert torch.count_nonzero(item["flows"][0]) == 0 and item["flows"][1].abs().sum() > 0


def test_dataloader_workers_collate_the_same_items(tmp_path):
    root = make_odometry(tmp_path / "odo", {"00": 9}, camera="image_2")
    cfg = cfg_for(root, "data.seq_len=3", "data.height=64", "data.width=64", "data.train_sequences=['00']")
    ds = build_dataset(cfg, "train")
    direct = [ds[(i, 2)] for i in range(4)]  # the main process uses OpenCV before the workers fork
    keys = [(i, 2) for i in range(4)]
    loader = torch.utils.data.DataLoader(ds, batch_size=2, sampler=keys, num_workers=2, timeout=120)
    batches = list(loader)
    assert batches[0]["images"].shape == (2, 3, 3, 64, 64) and batches[0]["flows"].shape == (2, 3, 2, 64, 64)
    assert batches[0]["sequence"] == ["00", "00"] and batches[1]["frame_ids"].tolist() == [[3, 4, 5], [4, 5, 6]]
    for b, (i, j) in zip(batches, [(0, 1), (2, 3)]):
        assert torch.equal(b["images"][0], direct[i]["images"]) and torch.equal(b["flows"][1], direct[j]["flows"])
        assert torch.equal(b["K"][1], direct[j]["K"])


@pytest.mark.parametrize("method", ["farneback", "dis"])
def test_item_flows_use_the_configured_method(tmp_path, method):
    from savo.data.flow import dense_flow, flow_params_for, normalise_flow, to_grey

    root = make_odometry(tmp_path / "odo", {"00": 6}, poses=False)
    cfg = cfg_for(root, "data.train_sequences=['00']", "data.augment=false", "data.seq_len=3",
                  "data.height=64", "data.width=96", f"data.flow_method={method}")
    ds = build_dataset(cfg, "train", with_flow=True)
    item = ds[0]
    a, b = (to_grey(ds.resized_frame("00", int(f))) for f in item["frame_ids"][:2])
    expected = normalise_flow(dense_flow(a, b, flow_params_for(method)), 96, 64).transpose(2, 0, 1)
    np.testing.assert_allclose(item["flows"][1].numpy(), expected, atol=1e-6)
    other = "dis" if method == "farneback" else "farneback"
    assert not np.allclose(expected, normalise_flow(dense_flow(a, b, flow_params_for(other)), 96, 64).transpose(2, 0, 1), atol=1e-4)
