"""KITTI raw: Eigen test scenes and static frames kept out of training, both cameras, calib."""

import pytest

from data_fixtures import make_raw
from savo.config import load_config
from savo.data import build_dataset
from savo.data.kitti_raw import default_val_drives, eigen_test_scenes, static_frames
from savo.errors import ConfigError, DataError

DRIVES = {
    "2011_09_26_drive_0001": 8,
    "2011_09_26_drive_0002": 8,  # an Eigen test scene
    "2011_09_26_drive_0005": 8,
    "2011_09_26_drive_0022": 12,  # static frames 0-4 in static_frames.txt
}


@pytest.fixture
def raw_root(tmp_path, kitti_data):
    return make_raw(tmp_path / "raw", DRIVES, kitti_data / "kitti_raw_calib" / "2011_09_26" / "calib_cam_to_cam.txt")


def cfg_for(root, *overrides):
    return load_config(None, ["model.use_tc=false", "data.kind=kitti_raw", f"data.root={root}", "data.seq_len=3",
                              "data.height=64", "data.width=192", *overrides])


def test_packaged_split_lists():
    scenes = eigen_test_scenes()
    assert len(scenes) == 28 and "2011_09_26_drive_0002" in scenes
    static = static_frames()
    assert static["2011_09_26_drive_0022_sync"] >= {0, 1, 2, 3, 4}


def test_eigen_training_split_excludes_test_scenes_and_static_frames(raw_root):
    cfg = cfg_for(raw_root)
    train, val = build_dataset(cfg, "train"), build_dataset(cfg, "val")
    # candidates 0001, 0005, 0022 (0002 is a test scene); the middle one is held out
    assert val.sequences == [
        "2011_09_26/2011_09_26_drive_0005_sync/image_02",
        "2011_09_26/2011_09_26_drive_0005_sync/image_03",
    ]
    assert train.sequences == [
        "2011_09_26/2011_09_26_drive_0001_sync/image_02",
        "2011_09_26/2011_09_26_drive_0001_sync/image_03",
        "2011_09_26/2011_09_26_drive_0022_sync/image_02",
        "2011_09_26/2011_09_26_drive_0022_sync/image_03",
    ]
    assert not any("drive_0002" in s for s in train.sequences + val.sequences)
    per_seq = {}
    for i in range(len(train)):
        seq, ids, prev = train.clip(i)
        per_seq.setdefault(seq, []).append(ids[0])
        if "0022" in seq:
            assert not set(ids) & {0, 1, 2, 3, 4}
    assert per_seq["2011_09_26/2011_09_26_drive_0001_sync/image_02"] == [1, 2, 3, 4, 5]
    # 0022: 12 frames, no clip frame in 0-4; frame 4 may still be the first clip's predecessor
    assert per_seq["2011_09_26/2011_09_26_drive_0022_sync/image_03"] == [5, 6, 7, 8, 9]


def test_intrinsics_from_p_rect_per_camera(raw_root):
    ds = build_dataset(cfg_for(raw_root, "data.augment=false"), "train", with_flow=False)
    K2 = ds.intrinsics(ds.sequences[0])
    K3 = ds.intrinsics(ds.sequences[1])
    assert K2[0, 0] == pytest.approx(7.215377e02) and K2[0, 2] == pytest.approx(6.095593e02)
    assert K3[1, 2] == pytest.approx(1.728540e02)
    item = ds[0]
    assert item["images"].shape == (3, 3, 64, 192)
    assert item["K"][0, 0].item() == pytest.approx(7.215377e02 * 192 / 130, rel=1e-5)  # fixture frames are 130 wide


def test_explicit_lists(raw_root):
    ds = build_dataset(cfg_for(raw_root, "data.train_sequences=['2011_09_26_drive_0005_sync']",
                               "data.val_sequences=['2011_09_26_drive_0001']"), "train")
    assert [s.split("/")[1] for s in ds.sequences] == ["2011_09_26_drive_0005_sync"] * 2
    with pytest.raises(ConfigError, match="Eigen test scene"):
        build_dataset(cfg_for(raw_root, "data.train_sequences=['2011_09_26_drive_0002']"), "train")
    with pytest.raises(DataError, match="drive_0099"):
        build_dataset(cfg_for(raw_root, "data.val_sequences=['2011_09_26_drive_0099']"), "val")


def test_default_val_drives_are_about_five_percent():
    drives = [f"d{i:03d}" for i in range(60)]
    val = default_val_drives(drives)
    assert len(val) == 3 and val == default_val_drives(list(reversed(drives)))
    assert default_val_drives(["only"]) == []
