"""The savo command itself: help, and one-line errors without tracebacks."""

from __future__ import annotations

import logging
import os

import pytest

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


def _parse(argv: list[str]):
    """The arguments ``savo ARGV`` would run with (parsing only: nothing runs)."""
    from savo.cli.main import build_parser, parse_args

    command = next(a for a in argv if not a.startswith("-"))
    return parse_args(build_parser(only=command), argv)


@pytest.mark.parametrize("command", ["train", "demo", "ablate"])
def test_overrides_may_stand_anywhere_on_the_command_line(command):
    args = _parse([command, "--config", "cpu", "data.kind=synthetic", "--out", "R", "data.root=W",
                   "--max-steps", "3", "optim.lr=1e-4", "data.kind=folder"])
    # all of them, in command-line order (so the later data.kind wins)
    assert args.overrides == ["data.kind=synthetic", "data.root=W", "optim.lr=1e-4", "data.kind=folder"]
    assert args.config == "cpu" and args.out == "R" and args.max_steps == 3


@pytest.mark.parametrize("command", ["train", "demo"])
def test_overrides_before_the_options_and_none_at_all(command):
    assert _parse([command, "data.root=W", "optim.lr=1e-4", "--out", "R"]).overrides == ["data.root=W", "optim.lr=1e-4"]
    assert _parse([command, "--out", "R"]).overrides == []


def test_an_override_after_an_option_reaches_the_config(capsys, tmp_path):
    # Once "unrecognized arguments: model.no_such_key=1"; now the config rejects the key.
    assert main(["train", "--config", "paper", "--out", str(tmp_path / "run"), "model.no_such_key=1"]) == 2
    err = capsys.readouterr().err
    assert "no_such_key" in err and "unrecognized" not in err


def test_unknown_arguments_are_still_usage_errors(capsys):
    for argv in (["train", "--out", "R", "--bogus"], ["eval-pose", "--gt", "g", "--pred", "p", "data.root=W"]):
        with pytest.raises(SystemExit) as e:
            _parse(argv)
        assert e.value.code == 2
        assert "unrecognized arguments: " + argv[-1] in capsys.readouterr().err


def test_quiet_and_verbose_before_or_after_the_command(capsys):
    assert _parse(["--quiet", "train", "--out", "R"]).quiet is True
    assert _parse(["train", "--out", "R", "--quiet"]).quiet is True
    assert _parse(["-v", "demo", "--out", "D"]).verbose is True
    assert _parse(["demo", "--out", "D", "--verbose"]).verbose is True
    plain = _parse(["train", "--out", "R"])
    assert plain.quiet is False and plain.verbose is False
    with pytest.raises(SystemExit):
        _parse(["--quiet", "train", "--out", "R", "--verbose"])
    assert "--quiet and --verbose" in capsys.readouterr().err


def test_every_subcommand_has_quiet_and_verbose(capsys):
    for name, _, _ in COMMANDS:
        with pytest.raises(SystemExit):
            main([name, "--help"])
        out = capsys.readouterr().out
        assert "--quiet" in out and "--verbose" in out, name


def test_library_messages_become_savo_lines_on_stderr(capsys):
    from savo.cli.main import configure_logging

    logger, root = logging.getLogger("savo.some.module"), logging.getLogger("savo")
    level = root.level
    try:
        configure_logging()
        configure_logging()  # idempotent: one handler
        logger.info("rendering %s", "things")
        logger.warning("a damaged file")
        logger.error("worse")
        logger.debug("details")
        err = capsys.readouterr().err
        assert "savo: rendering things\n" in err and "savo: warning: a damaged file\n" in err
        assert "savo: error: worse\n" in err and "details" not in err
        assert err.count("rendering") == 1
        configure_logging(quiet=True)
        logger.info("rendering again")
        logger.warning("still shown")
        err = capsys.readouterr().err
        assert "rendering again" not in err and "savo: warning: still shown" in err
        configure_logging(verbose=True)
        logger.debug("details")
        assert "savo: debug: details" in capsys.readouterr().err
    finally:
        root.setLevel(level)


def test_training_commands_bound_openmp_spinning_unless_the_user_chose(monkeypatch):
    from savo.cli import TRAINING_GOMP_SPINCOUNT, limit_openmp_spinning

    monkeypatch.delenv("OMP_WAIT_POLICY", raising=False)
    monkeypatch.delenv("GOMP_SPINCOUNT", raising=False)
    limit_openmp_spinning()
    assert os.environ["GOMP_SPINCOUNT"] == TRAINING_GOMP_SPINCOUNT

    # A user's own choice wins: GOMP_SPINCOUNT would override their OMP_WAIT_POLICY in libgomp.
    monkeypatch.delenv("GOMP_SPINCOUNT")
    monkeypatch.setenv("OMP_WAIT_POLICY", "PASSIVE")
    limit_openmp_spinning()
    assert "GOMP_SPINCOUNT" not in os.environ
    monkeypatch.delenv("OMP_WAIT_POLICY")
    monkeypatch.setenv("GOMP_SPINCOUNT", "0")
    limit_openmp_spinning()
    assert os.environ["GOMP_SPINCOUNT"] == "0"
