"""Fixtures of the inference tests (builders in infer_fixtures.py)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from infer_fixtures import make_checkpoint, scene_frames


@pytest.fixture(autouse=True)
def _one_torch_thread():
    """Tiny models on a shared 2-core machine: one thread avoids oversubscription (6x faster)."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture(scope="session")
def tiny_ckpt(tmp_path_factory) -> Path:
    """The full model (codes, LSTM, pose codes, mask) at 64x96."""
    return make_checkpoint(tmp_path_factory.mktemp("ckpt") / "tiny.pt")


@pytest.fixture(scope="session")
def dis_ckpt(tmp_path_factory) -> Path:
    """The full model trained on DIS flow (data.flow_method=dis): inference must use DIS too."""
    return make_checkpoint(tmp_path_factory.mktemp("ckpt_dis") / "dis.pt", ["data.flow_method=dis"], seed=2)


@pytest.fixture(scope="session")
def baseline_ckpt(tmp_path_factory) -> Path:
    """No codes, no LSTM, no flow into the pose net (the paper's single-view baseline): no flow at all."""
    return make_checkpoint(
        tmp_path_factory.mktemp("ckpt_base") / "base.pt",
        ["model.use_code=false", "model.use_lstm=false", "model.pose_uses_flow=false"],
        seed=1,
    )


@pytest.fixture
def frames() -> list[np.ndarray]:
    return scene_frames()
