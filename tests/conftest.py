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
