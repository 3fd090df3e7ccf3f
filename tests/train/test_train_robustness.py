"""``savo train`` with damaged run folders, damaged ``--init`` / ``--resume`` checkpoints, a full
disk and arguments out of range (issue 13): one ``savo: error:`` line (exit 2) or a warning
and a run that carries on; nothing a run had written is lost."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
import torch

from robustness_helpers import fill_disk, temporaries, user_error
from savo.cli.main import main
from savo.train.checkpoint import CheckpointDir, load_checkpoint
from train_helpers import read_records, training_records


def _train(capsys, *args) -> tuple[int, str]:
    rc = main(["train", *map(str, args)])
    return rc, capsys.readouterr().err


@pytest.fixture(scope="module")
def run4(tiny, tmp_path_factory) -> Path:
    """A finished run of 4 steps: step_0000002.pt, step_0000004.pt, last.pt (= step 4)."""
    out = tmp_path_factory.mktemp("run4") / "run"
    torch.set_num_threads(1)
    assert main(["train", "--config", "cpu", *tiny, "train.val_every=0", "--out", str(out), "--max-steps", "4"]) == 0
    return out


@pytest.fixture
def run(run4, tmp_path) -> Path:
    """A private copy of ``run4`` (hard links become copies: break them on purpose below)."""
    out = tmp_path / "run"
    shutil.copytree(run4, out)
    return out


def _truncate(path: Path) -> None:
    data = path.read_bytes()
    with open(path, "r+b") as f:  # in place: a hard link (last.pt -> step file) breaks with it
        f.truncate(len(data) // 3)


def test_resume_falls_back_to_the_newest_intact_checkpoint_and_says_so(run, capsys):
    ck = run / "checkpoints"
    _truncate(ck / "step_0000004.pt")
    _truncate(ck / "last.pt")
    rc, err = _train(capsys, "--out", run, "--max-steps", "6", "--resume")
    assert rc == 0, err
    assert f"savo: warning: {ck / 'last.pt'}: corrupt or truncated checkpoint" in err
    assert f"resuming from the newest intact checkpoint {ck / 'step_0000002.pt'} (step 2) instead" in err
    assert f"resumed from {ck / 'step_0000002.pt'} at step 2" in err
    # The damaged files are kept under another name, out of rotation and of the next resume.
    assert (ck / "last.pt.damaged").is_file() and (ck / "step_0000004.pt.damaged").is_file()
    assert load_checkpoint(ck / "last.pt")["step"] == 6
    assert sorted(training_records(run)) == list(range(1, 7))  # steps 3-4 redone once, no duplicate


def test_resume_when_no_checkpoint_loads(run, capsys):
    ck = run / "checkpoints"
    for p in list(ck.glob("*.pt")):
        if p.name != "best.pt":
            _truncate(p)
    rc, err = _train(capsys, "--out", run, "--max-steps", "6", "--resume")
    assert rc == 2 and "no checkpoint of this run loads" in user_error(err, ck)


def test_resume_after_a_torn_metrics_line_and_stale_temporaries(run, capsys):
    ck = run / "checkpoints"
    with open(run / "metrics.jsonl", "ab") as f:  # what a crash mid-line leaves
        f.write(b'{"step": 5, "total": 0.1\xe2\x82')
    (ck / ".step_0000006.pt.k3j4h5g6.tmp").write_bytes(b"half a checkpoint")
    (ck / ".last.pt.a1b2c3d4.tmp").write_bytes(b"")
    rc, err = _train(capsys, "--out", run, "--max-steps", "5", "--resume")
    assert rc == 0, err
    assert f"savo: warning: {run / 'metrics.jsonl'}: dropped 1 damaged line(s) (line 5" in err
    assert sorted(training_records(run)) == [1, 2, 3, 4, 5]
    assert all(isinstance(r, dict) for r in read_records(run))  # every line parses again
    assert temporaries(ck) == []


def test_full_disk_while_saving_a_checkpoint_keeps_the_previous_one(run, capsys, monkeypatch):
    ck = CheckpointDir(run / "checkpoints")
    hits = fill_disk(monkeypatch, "step_0000006.pt", budget=4096)
    rc, err = _train(capsys, "--out", run, "--max-steps", "6", "--resume")
    assert hits and rc == 2
    assert "No space left on device" in user_error(err, ck.root / "step_0000006.pt")
    assert load_checkpoint(ck.last)["step"] == 4 and not (ck.root / "step_0000006.pt").exists()
    assert temporaries(ck.root) == []
    monkeypatch.undo()  # space freed: the same command carries on
    rc, err = _train(capsys, "--out", run, "--max-steps", "6", "--resume")
    assert rc == 0, err
    assert load_checkpoint(ck.last)["step"] == 6


def test_resume_with_a_config_of_another_architecture(run, tiny, capsys):
    rc, err = _train(capsys, "--config", "cpu", *tiny, "model.encoder_channels=[8,8,16,16,16,32]", "--out", run,
                     "--max-steps", "6", "--resume")
    line = user_error(err, run / "checkpoints" / "last.pt")
    assert rc == 2 and "weights do not fit the configured model (another architecture" in line and "of another shape" in line


@pytest.mark.parametrize("kind", ["truncated", "empty", "other architecture"])
def test_bad_init_checkpoint_fails_before_any_work(kind, run4, tiny, tmp_path, capsys):
    bad = tmp_path / "init.pt"
    if kind == "truncated":
        bad.write_bytes((run4 / "checkpoints" / "last.pt").read_bytes()[:5000])
        expected = "corrupt or truncated checkpoint"
    elif kind == "empty":
        bad.write_bytes(b"")
        expected = "the file is empty"
    else:
        from savo.config import load_config
        from savo.train.checkpoint import make_checkpoint, save_checkpoint

        save_checkpoint(bad, make_checkpoint(step=3, config=load_config("cpu"), model=torch.nn.Linear(3, 2)))
        expected = "none of its 2 weights fits the configured model"
    out = tmp_path / "finetune"
    rc, err = _train(capsys, "--config", "cpu", *tiny, "--out", out, "--max-steps", "1", "--init", bad)
    assert rc == 2 and expected in user_error(err, bad)
    assert not out.exists()  # nothing was started


@pytest.mark.parametrize(
    "extra, message",
    [
        (["data.heigth=64"], "data: unknown key 'heigth' (known: augment,"),
        (["nosuch.key=1"], "unknown key 'nosuch' (known: data, loss, model, optim, train)"),
        (["data.seq_len=abc"], "data.seq_len: expected int, got 'abc'"),
        (["data.height="], "data.height: expected int, got no value (null)"),
        (["optim.grad_clip=abc"], "optim.grad_clip: expected float or null, got 'abc'"),
        (["model.use_gan=maybe"], "model.use_gan: expected true or false, got 'maybe'"),
        (["data.height=0"], "data.height and data.width must be multiples of 32 and at least 64; got 0x96"),
        (["data.width=-64"], "must be multiples of 32 and at least 64; got 64x-64"),
        (["optim.batch_size=0"], "optim.batch_size must be an integer >= 1, got 0"),
        (["optim.max_steps=-5"], "optim.max_steps must be an integer >= 0"),
        (["train.max_minutes=-1"], "train.max_minutes must be a number >= 0 (0: no limit), got -1.0"),
        (["data.seq_len=0"], "data.seq_len must be at least 2, got 0"),
        (["data.num_workers=-1"], "data.num_workers must be an integer >= 0"),
        (["--max-steps", "-1"], "--max-steps must be >= 0, got -1"),
    ],
)
def test_train_arguments_out_of_range(extra, message, tiny, tmp_path, capsys):
    out = tmp_path / "run"
    steps = [] if any("max_steps" in a or a == "--max-steps" for a in extra) else ["--max-steps", "1"]
    rc, err = _train(capsys, "--config", "cpu", *tiny, *extra, "--out", out, *steps)
    assert rc == 2 and message in user_error(err)
    assert not out.exists()


def test_out_that_is_a_file_and_cuda_without_cuda(tiny, tmp_path, capsys, monkeypatch):
    existing = tmp_path / "notes.txt"
    existing.write_text("mine")
    rc, err = _train(capsys, "--config", "cpu", *tiny, "--out", existing, "--max-steps", "1")
    assert rc == 2 and "exists and is not a folder" in user_error(err, existing)
    assert existing.read_text() == "mine"
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    rc, err = _train(capsys, "--config", "cpu", *tiny, "--out", tmp_path / "run", "--max-steps", "1", "--device", "cuda")
    assert rc == 2 and "device 'cuda' requested but CUDA is not available" in user_error(err)


def test_full_disk_while_appending_to_metrics_keeps_the_lines_before(tmp_path):
    from robustness_helpers import _FillingFile
    from savo.errors import DataError
    from savo.train.logging import MetricsLog, read_metrics

    log = MetricsLog(tmp_path / "metrics.jsonl")
    log.write({"step": 1, "total": 0.5})
    log._file = _FillingFile(log._file, budget=10)  # the disk fills up now
    with pytest.raises(DataError, match=r"metrics.jsonl: cannot append the step-2 record \(No space left on device\)"):
        log.write({"step": 2, "total": 0.4, "padding": "x" * 100})
    log.close()  # no second error from the buffered bytes
    assert [r["step"] for r in read_metrics(tmp_path / "metrics.jsonl")] == [1]
