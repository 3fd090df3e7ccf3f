"""A synthetic world that a killed ``savo synth`` left half written (issue 13): training and
check-data name it and say how to finish it; the same ``savo synth`` finishes it; a cached
world found incomplete is rendered again with a warning."""

from __future__ import annotations

import json
import logging

import pytest

from robustness_helpers import user_error
from savo.cli.main import main
from savo.config import load_config
from savo.data import build_dataset
from savo.data.synthetic import ensure_synthetic_world, synthetic_world_dir
from savo.errors import DataError

ARGS = ["--sequences", "2", "--frames", "5", "--height", "64", "--width", "64", "--quiet"]


def _half_written(root):
    """What SIGKILL during sequence 01 leaves: world.json not complete, 01 short of frames and poses."""
    assert main(["synth", "--out", str(root), *ARGS]) == 0
    info = json.loads((root / "world.json").read_text())
    (root / "world.json").write_text(json.dumps({**info, "complete": False}))
    (root / "poses" / "01.txt").unlink()
    for name in ("000003.png", "000004.png"):
        (root / "sequences" / "01" / "image_2" / name).unlink()


def _train_args(root):
    return ["--config", "cpu", "data.kind=synthetic", f"data.root={root}", "data.height=64", "data.width=64",
            "data.seq_len=3", "loss.tc_spans=[2]", "data.num_workers=0"]


def test_half_written_world_is_named_and_finished_by_the_same_command(tmp_path, capsys):
    root = tmp_path / "world"
    _half_written(root)
    capsys.readouterr()
    rc = main(["train", *_train_args(root), "--out", str(tmp_path / "run"), "--max-steps", "1"])
    line = user_error(capsys.readouterr().err, root)
    assert rc == 2 and "half-written synthetic world (sequence(s) 01 incomplete" in line
    assert f"savo synth --out {root} --sequences 2 --frames 5 --height 64 --width 64 --seed 0 again" in line
    assert not (tmp_path / "run").exists()
    assert main(["check-data", *_train_args(root)]) == 1
    assert "half-written synthetic world" in capsys.readouterr().out
    # The command it names finishes the world (sequence 00 is kept), and the data is usable.
    assert main(["synth", "--out", str(root), *ARGS]) == 0
    assert json.loads((root / "world.json").read_text())["complete"] is True
    ds = build_dataset(load_config(_train_args(root)[1], _train_args(root)[2:]), "train")
    assert len(ds) > 0


def test_world_json_not_marked_complete(tmp_path):
    root = tmp_path / "world"
    assert main(["synth", "--out", str(root), *ARGS]) == 0
    info = json.loads((root / "world.json").read_text())
    (root / "world.json").write_text(json.dumps({**info, "complete": False}))
    with pytest.raises(DataError, match="half-written synthetic world \\(not marked complete"):
        build_dataset(load_config("cpu", _train_args(root)[2:]), "train")


def test_incomplete_cached_world_is_rendered_again(tmp_path, caplog):
    cfg = load_config("cpu", [f"data.cache_dir={tmp_path}", "data.synth.sequences=2", "data.synth.frames=4",
                              "data.height=64", "data.width=64", "data.seq_len=3", "loss.tc_spans=[2]"])
    from savo.synth import render_world

    def here(out, **kw):  # in this process (spawned workers cost seconds on a small machine)
        return render_world(out, **{**kw, "workers": 1})

    root = ensure_synthetic_world(cfg, progress=False, render=here)
    assert root == synthetic_world_dir(cfg)
    lost = root / "sequences" / "01" / "depth" / "000002.png"
    lost.unlink()  # a cache damaged from outside (a cleaner, a copy cut short)
    with caplog.at_level(logging.WARNING, logger="savo"):
        again = ensure_synthetic_world(cfg, progress=False, render=here)
    assert again == root and lost.is_file()
    assert f"the cached synthetic world {root} is incomplete; rendering it again" in caplog.text
    assert not list(tmp_path.glob(".synth-*"))  # no temporary or stale folder left beside it
