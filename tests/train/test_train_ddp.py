"""Two gloo processes under torchrun: one run folder, identical weights on both ranks."""

from __future__ import annotations

import subprocess
import sys
import textwrap

import torch

from savo.models.sequence_model import SequenceModel
from savo.train.checkpoint import checkpoint_config, load_checkpoint
from train_helpers import read_records, subprocess_env

# `savo train` exactly as the CLI runs it, plus a dump of each rank's weights at the end.
LAUNCHED = textwrap.dedent(
    """
    import sys
    import torch
    import savo.train.trainer as trainer
    from savo.cli.main import main

    dump_dir = sys.argv.pop(1)
    run = trainer.Trainer.run

    def run_and_dump(self):
        result = run(self)
        torch.save(
            {
                "params": {n: p.detach().clone() for n, p in self.model.named_parameters()},
                "disc": {k: v.clone() for k, v in self.discriminator.state_dict().items()},
                "rank": self.ctx.rank,
                "world_size": self.ctx.world_size,
            },
            f"{dump_dir}/rank{self.ctx.rank}.pt",
        )
        return result

    trainer.Trainer.run = run_and_dump
    sys.exit(main(sys.argv[1:]))
    """
)


def test_two_gloo_processes_train_in_lockstep(tiny, tmp_path):
    script = tmp_path / "launch.py"
    script.write_text(LAUNCHED)
    out = tmp_path / "run"
    cmd = [
        sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "2",
        str(script), str(tmp_path),
        "train", "--config", "cpu", *tiny, "train.val_every=2", "--out", str(out), "--max-steps", "2", "--device", "cpu",
    ]  # fmt: skip
    done = subprocess.run(cmd, env=subprocess_env(), capture_output=True, text=True, timeout=180)
    assert done.returncode == 0, done.stderr[-4000:]
    r0, r1 = (torch.load(tmp_path / f"rank{r}.pt", weights_only=True) for r in (0, 1))
    assert (r0["rank"], r1["rank"], r0["world_size"]) == (0, 1, 2)
    for name, p in r0["params"].items():
        assert torch.equal(p, r1["params"][name]), f"generator parameter {name} differs between ranks"
    for name, v in r0["disc"].items():
        assert torch.equal(v, r1["disc"][name]), f"discriminator entry {name} differs between ranks"
    # One writer: a single metrics file with each step once, one TensorBoard event file.
    assert [r["step"] for r in read_records(out)] == [0, 1, 2]
    assert len(list((out / "tb").glob("events.out.tfevents.*"))) == 1
    ckpt = load_checkpoint(out / "checkpoints" / "last.pt")
    assert ckpt["world_size"] == 2 and len(ckpt["rng_ranks"]) == 2
    assert ckpt["data_state"]["world_size"] == 2
    # The checkpoint holds those weights, and they moved away from the initial ones.
    assert all(torch.equal(ckpt["model"][n], p) for n, p in r0["params"].items())
    cfg = checkpoint_config(ckpt)
    torch.manual_seed(cfg.train.seed)
    initial = dict(SequenceModel.from_config(cfg).named_parameters())
    moved = [n for n, p in r0["params"].items() if not torch.equal(p, initial[n].detach())]
    assert len(moved) > len(initial) // 2
