"""The savo command itself: help, and one-line errors without tracebacks."""

from __future__ import annotations

from savo.cli.main import COMMANDS, main


def test_help_lists_every_subcommand(capsys):
    assert main([]) == 2
    out = capsys.readouterr().out
    for name, _, _ in COMMANDS:
        assert name in out


def test_every_subcommand_has_help(capsys):
    for name, _, _ in COMMANDS:
        try:
            main([name, "--help"])
        except SystemExit as e:
            assert e.code == 0
        assert "usage: savo " + name in capsys.readouterr().out


def test_user_error_is_one_line_and_exit_2(capsys, tmp_path):
    code = main(["train", "--config", "paper", "model.no_such_key=1", "--out", str(tmp_path / "run")])
    assert code == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("savo: error:") and "no_such_key" in err
    assert "Traceback" not in err and len(err.splitlines()) == 1
