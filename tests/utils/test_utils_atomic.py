"""Interrupted writes (issue 13): a full disk or a SIGKILL while savo writes a checkpoint, a
report or a trajectory leaves the previous version intact and nothing partial under its name."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from robustness_helpers import fill_disk, temporaries
from savo.errors import DataError
from savo.utils.atomic import atomic_write_json, atomic_write_text, remove_stale_temporaries

REPO = Path(__file__).resolve().parents[2]


def test_full_disk_keeps_the_previous_text_file_and_leaves_no_temporary(tmp_path, monkeypatch):
    path = tmp_path / "report.json"
    atomic_write_json(path, {"version": 1})
    fill_disk(monkeypatch, "report.json", budget=5)
    with pytest.raises(DataError, match=r"report.json: cannot write \(No space left on device\); the previous file is unchanged"):
        atomic_write_json(path, {"version": 2, "padding": "x" * 10000})
    assert json.loads(path.read_text()) == {"version": 1}
    assert temporaries(tmp_path) == []


def test_full_disk_while_saving_a_checkpoint_keeps_last_pt(tmp_path, monkeypatch):
    """torch.save wraps the failed write in a RuntimeError: still a DataError naming the file."""
    import torch

    from savo.config import load_config
    from savo.train.checkpoint import CheckpointDir, load_checkpoint, make_checkpoint

    cfg = load_config("cpu")
    net = torch.nn.Linear(64, 64)
    ckdir = CheckpointDir(tmp_path / "checkpoints", keep_last=3)
    ckdir.save(make_checkpoint(step=1, config=cfg, model=net))
    hits = fill_disk(monkeypatch, "step_0000002.pt", budget=2000)
    with pytest.raises(DataError, match="step_0000002.pt: cannot write .*No space left on device.*no file was written"):
        ckdir.save(make_checkpoint(step=2, config=cfg, model=net))
    assert hits, "the checkpoint write did not go through the full disk"
    assert load_checkpoint(ckdir.last)["step"] == 1
    assert [s for s, _ in ckdir.step_files()] == [1]
    assert temporaries(tmp_path) == []


def test_full_disk_while_writing_a_trajectory(tmp_path, monkeypatch):
    from savo.infer.stream.writers import write_trajectory_files
    from savo.io.poses import read_trajectory

    poses = np.tile(np.eye(4), (50, 1, 1))
    poses[:, 2, 3] = np.arange(50)
    write_trajectory_files(tmp_path, poses, fps=10.0)
    before = (tmp_path / "trajectory_kitti.txt").read_bytes()
    fill_disk(monkeypatch, "trajectory_kitti.txt", budget=300)
    moved = poses.copy()
    moved[:, 0, 3] = 1.0
    with pytest.raises(DataError, match="trajectory_kitti.txt: cannot write"):
        write_trajectory_files(tmp_path, moved, fps=10.0)
    assert (tmp_path / "trajectory_kitti.txt").read_bytes() == before
    assert len(read_trajectory(tmp_path / "trajectory_kitti.txt")) == 50
    assert temporaries(tmp_path) == []


def test_full_disk_in_a_cli_report_is_one_line_and_keeps_the_old_report(tmp_path, monkeypatch, capsys):
    from savo.cli.main import main

    gt = tmp_path / "gt.npz"
    rng = np.random.default_rng(0)
    np.savez(gt, data=(rng.random((2, 16, 24)) * 20 + 1).astype(np.float32))
    pred = tmp_path / "pred.npy"
    np.save(pred, (rng.random((2, 8, 12)) + 0.5).astype(np.float32))
    out = tmp_path / "depth.json"
    out.write_text('{"old": true}\n')
    fill_disk(monkeypatch, "depth.json", budget=10)
    rc = main(["eval-depth", "--pred-npy", str(pred), "--gt-npz", str(gt), "--no-garg-crop", "--json", str(out)])
    err = capsys.readouterr().err
    assert rc == 2
    assert err.count("\n") == 1 and "Traceback" not in err
    assert "depth.json: cannot write (No space left on device)" in err
    assert out.read_text() == '{"old": true}\n'
    assert temporaries(tmp_path) == []


def test_writing_onto_a_folder_or_under_a_file_names_the_path(tmp_path):
    (tmp_path / "folder").mkdir()
    with pytest.raises(DataError, match="folder: is a folder; expected the name of a file"):
        atomic_write_text(tmp_path / "folder", "x")
    (tmp_path / "plain").write_text("x")
    with pytest.raises(DataError, match=r"plain is a file, not a folder"):
        atomic_write_text(tmp_path / "plain" / "sub" / "out.txt", "x")


# A child that writes version 1 of a file, then starts version 2 and stops half-way through
# its bytes (announcing it in `marker`) until the test kills it with SIGKILL.
CHILD = r"""
import os, sys, time
from pathlib import Path
kind, folder = sys.argv[1], Path(sys.argv[2])
marker = folder / "killed-mid-write"
import numpy as np
from savo.utils import atomic

def write(version):
    if kind == "checkpoint":
        import torch
        atomic.atomic_torch_save({"version": version, "w": torch.full((300000,), float(version))}, folder / "last.pt")
    elif kind == "report":
        atomic.atomic_write_json(folder / "report.json", {"version": version, "rows": list(range(20000))})
    else:
        from savo.io.poses import write_kitti_poses
        poses = np.tile(np.eye(4), (2000, 1, 1)); poses[:, 0, 3] = version
        write_kitti_poses(folder / "trajectory_kitti.txt", poses)

write(1)
real_fdopen = os.fdopen
class Stalling:
    def __init__(self, f): self.f, self.n = f, 0
    def write(self, data):
        self.n += len(data)
        if self.n > 20000:  # half-way: part of version 2 is in the temporary file
            self.f.write(data[: len(data) // 2]); self.f.flush()
            marker.write_text("now")
            time.sleep(120)
        return self.f.write(data)
    def __enter__(self): return self
    def __exit__(self, *a): self.f.close()
    def __getattr__(self, k): return getattr(self.f, k)
os.fdopen = lambda fd, *a, **k: Stalling(real_fdopen(fd, *a, **k))
write(2)
"""


@pytest.mark.parametrize("kind", ["checkpoint", "report", "trajectory"])
def test_sigkill_mid_write_leaves_the_previous_version(kind, tmp_path):
    env = dict(os.environ, OMP_NUM_THREADS="1", PYTHONPATH=str(REPO / "src") + os.pathsep + os.environ.get("PYTHONPATH", ""))
    proc = subprocess.Popen([sys.executable, "-c", CHILD, kind, str(tmp_path)], env=env, stderr=subprocess.PIPE)
    marker = tmp_path / "killed-mid-write"
    try:
        deadline = time.monotonic() + 60
        while not marker.exists() and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.02)
        assert marker.exists(), f"the child never reached the write: {proc.stderr.read().decode()[-2000:]}"
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == -signal.SIGKILL
    stale = temporaries(tmp_path)
    assert len(stale) == 1 and stale[0].stat().st_size > 0  # the half-written version 2, hidden
    if kind == "checkpoint":
        import torch

        state = torch.load(tmp_path / "last.pt", weights_only=True)
        assert state["version"] == 1 and bool((state["w"] == 1.0).all())
        name = "last.pt"
    elif kind == "report":
        assert json.loads((tmp_path / "report.json").read_text())["version"] == 1
        name = "report.json"
    else:
        from savo.io.poses import read_trajectory

        traj = read_trajectory(tmp_path / "trajectory_kitti.txt")
        assert len(traj) == 2000 and np.all(traj.poses[:, 0, 3] == 1.0)
        name = "trajectory_kitti.txt"
    # What a killed write leaves is only ever a hidden temporary, removed by the next run.
    assert sorted(p.name for p in tmp_path.iterdir() if not p.name.startswith(".")) == sorted([name, marker.name])
    assert remove_stale_temporaries(tmp_path, (name,)) == stale and temporaries(tmp_path) == []
