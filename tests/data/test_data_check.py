"""savo check-data: every broken file is reported with its path, and the exit code says so."""

import pytest

from data_fixtures import make_odometry, straight_poses, write_poses
from savo.cli.main import main
from savo.config import load_config
from savo.data.check import check_dataset


def overrides(root, train="['00','01','02','03']"):
    return ["model.use_tc=false", "data.kind=kitti_odometry", f"data.root={root}", "data.seq_len=4",
            "data.height=64", "data.width=64", f"data.train_sequences={train}", "data.val_sequences=['04']"]


@pytest.fixture
def root(tmp_path):
    return make_odometry(tmp_path / "odo", {"00": 10, "01": 10, "02": 10, "03": 3, "04": 6}, hw=(24, 64))


def test_clean_dataset_passes(root, capsys):
    assert main(["check-data", *overrides(root, train="['00','01','02']")]) == 0
    out = capsys.readouterr().out
    assert "no problems found" in out
    assert "train: 3 sequences, 30 frames, 18 clips" in out and "val: 1 sequences, 6 frames, 1 clips" in out


def test_problems_are_found_and_named(root, capsys):
    seqs = root / "sequences"
    (seqs / "00" / "image_2" / "000005.png").unlink()  # deleted frame in the middle
    (seqs / "01" / "image_2" / "000009.png").unlink()  # deleted last frame (times.txt lists 10)
    (seqs / "01" / "image_2" / "000003.png").write_bytes(b"\x89PNG\r\n\x1a\n not really")  # corrupt
    (seqs / "02" / "calib.txt").write_text("P0: 1.0 0.0 x\n")  # malformed calib
    write_poses(root / "poses" / "04.txt", straight_poses(4))  # 4 poses for 6 frames
    rc = main(["check-data", *overrides(root)])
    out = capsys.readouterr().out
    assert rc == 1
    assert f"{seqs / '00' / 'image_2' / '000005.png'}: frame listed in" in out
    assert f"{seqs / '01' / 'image_2' / '000009.png'}: frame listed in" in out
    assert f"{seqs / '01' / 'image_2' / '000003.png'}: cannot decode image" in out
    assert f"{seqs / '02' / 'calib.txt'}: line 1 (P0): not a number" in out
    assert f"{seqs / '03'}: only 3 frames: too short for one clip of data.seq_len=4" in out
    assert f"{root / 'poses' / '04.txt'}: 4 poses, but the frames of 04 go up to 5" in out
    assert "6 problem(s)" in out


def test_quick_mode_checks_existence_only(root):
    (root / "sequences" / "00" / "image_2" / "000004.png").unlink()
    (root / "sequences" / "01" / "image_2" / "000002.png").write_bytes(b"broken")
    report = check_dataset(load_config(None, overrides(root)), quick=True, progress=False)
    paths = [p for p, _ in report.problems]
    assert paths == [str(root / "sequences" / "00" / "image_2" / "000004.png"), str(root / "sequences" / "03")]
    full = check_dataset(load_config(None, overrides(root)), quick=False, progress=False)
    assert str(root / "sequences" / "01" / "image_2" / "000002.png") in [p for p, _ in full.problems]
    with pytest.raises(Exception, match="dataset problem"):
        full.raise_if_problems()


def test_missing_root_is_reported_not_raised(tmp_path, capsys):
    rc = main(["check-data", "model.use_tc=false", "data.kind=kitti_raw", f"data.root={tmp_path / 'nope'}"])
    out = capsys.readouterr().out
    assert rc == 1 and f"{tmp_path / 'nope'}: KITTI raw folder not found" in out
