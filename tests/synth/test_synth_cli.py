"""``savo synth``: summary on success, one-line errors (exit 2) on bad arguments or folders."""

from __future__ import annotations

import pytest

from savo.cli.main import main


def _error(capsys, argv):
    rc = main(argv)
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2
    assert len(err) == 1 and err[0].startswith("savo: error: "), err
    return err[0]


def test_renders_and_prints_a_summary_then_reuses(tmp_path, capsys):
    out = tmp_path / "w"
    args = ["synth", "--out", str(out), "--sequences", "1", "--frames", "2", "--height", "32", "--width", "64", "--quiet"]
    assert main(args) == 0
    text = capsys.readouterr().out
    assert "1 sequences x 2 frames at 32x64" in text and str(out) in text
    assert (out / "sequences" / "00" / "image_2" / "000001.png").is_file()
    assert main(args) == 0
    assert "nothing rendered" in capsys.readouterr().out
    msg = _error(capsys, args[:-1] + ["--seed", "3"])
    assert "different synthetic world" in msg and "--overwrite" in msg
    assert main(args + ["--seed", "3", "--overwrite"]) == 0


@pytest.mark.parametrize(
    "extra, words",
    [
        (["--frames", "0"], "--frames"),
        (["--frames", "-3"], "--frames"),
        (["--sequences", "0"], "--sequences"),
        (["--height", "31"], "--height"),
        (["--width", "16"], "--width"),
        (["--height", "-64"], "--height"),
        (["--workers", "0"], "--workers"),
    ],
)
def test_bad_arguments(tmp_path, capsys, extra, words):
    msg = _error(capsys, ["synth", "--out", str(tmp_path / "w"), "--quiet", *extra])
    assert words in msg
    assert not (tmp_path / "w").exists()


def test_unusable_output_folders(tmp_path, capsys):
    afile = tmp_path / "file.txt"
    afile.write_text("x")
    assert "not a folder" in _error(capsys, ["synth", "--out", str(afile), "--quiet"])
    assert "cannot write" in _error(capsys, ["synth", "--out", str(afile / "sub"), "--quiet", "--frames", "1"])
    other = tmp_path / "other"
    other.mkdir()
    (other / "notes.txt").write_text("mine")
    assert "not empty" in _error(capsys, ["synth", "--out", str(other), "--quiet"])
    assert (other / "notes.txt").read_text() == "mine"
