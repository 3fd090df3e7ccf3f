"""Shared fixtures. Real KITTI samples live in ../shared/data (or $SAVO_DATA); tests that
need them skip with the reason when that folder is absent."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def shared_data_root() -> Path | None:
    env = os.environ.get("SAVO_DATA")
    root = Path(env) if env else REPO.parent / "shared" / "data"
    return root if root.is_dir() else None


@pytest.fixture(scope="session")
def kitti_data() -> Path:
    """The folder of real KITTI samples; skips the test when it is not there."""
    root = shared_data_root()
    if root is None:
        pytest.skip("real KITTI samples not found: set SAVO_DATA or place them at ../shared/data")
    return root


def pytest_configure(config):
    """``auto`` precision (the CPU preset's ``train.amp``, the engine's ``--precision``) would
    pick bf16 on a CPU with AMX, and the exactness tests compare against fp32: the whole
    session (session fixtures and subprocesses included) runs with SAVO_PRECISION=fp32. The
    bf16 paths have their own tests (test_infer_precision.py, test_train_precision.py),
    which set or clear SAVO_PRECISION themselves."""
    os.environ["SAVO_PRECISION"] = "fp32"
