"""A non-finite loss skips its step; too many in a row stop the run, keeping the last good checkpoint."""

from __future__ import annotations

import torch

from savo.cli.main import main
from savo.train.checkpoint import CheckpointDir, load_checkpoint
from train_helpers import read_records


def test_nonfinite_steps_are_skipped_then_the_run_stops(tiny, tmp_path, monkeypatch, capsys):
    import savo.train.step as step_module

    real = step_module.compute_generator_losses
    calls = {"n": 0}
    poisoned_steps = {3} | set(range(5, 100))  # one isolated bad step, then bad for good

    def poisoned(outputs, batch, cfg, discriminator=None, step=None):
        calls["n"] += 1
        losses = real(outputs, batch, cfg, discriminator=discriminator, step=step)
        if calls["n"] in poisoned_steps:
            losses["total"] = losses["total"] * float("nan")
        return losses

    monkeypatch.setattr(step_module, "compute_generator_losses", poisoned)
    out = tmp_path / "run"
    argv = ["train", "--config", "cpu", *tiny, "train.max_nonfinite=3", "train.val_every=0"]
    rc = main(argv + ["--out", str(out), "--max-steps", "20"])
    err = capsys.readouterr().err
    assert rc == 2
    assert "savo: error: training stopped at step 7: 3 non-finite steps in a row" in err
    assert "warning: step 3 skipped (non-finite generator loss); 1 in a row" in err
    recs = {r["step"]: r for r in read_records(out)}
    assert sorted(recs) == list(range(1, 8))
    assert [s for s, r in recs.items() if r.get("skipped")] == [3, 5, 6, 7]
    assert recs[3]["total"] is None and recs[4]["total"] > 0
    # The last good checkpoint is the one of step 4 (step 6 was skipped, so nothing was saved).
    ckdir = CheckpointDir(out / "checkpoints")
    assert [s for s, _ in ckdir.step_files()] == [2, 4]
    last = load_checkpoint(ckdir.last)
    assert last["step"] == 4
    assert all(torch.isfinite(v.float()).all() for v in last["model"].values())
    # Skipped steps made no Adam update and left no BatchNorm statistics behind: 3 of 4 counted.
    assert {float(s["step"]) for s in last["optimizers"]["generator"]["state"].values()} == {3.0}
    tracked = [v for k, v in last["model"].items() if k.endswith("num_batches_tracked")]
    assert tracked and all(int(t) == 3 for t in tracked)
