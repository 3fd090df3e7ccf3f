"""Fixtures of the trainer tests: a tiny synthetic world (rendered once per session) and a
tiny full-model config that trains on it in a fraction of a second per step."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from train_helpers import tiny_overrides


@pytest.fixture(scope="session")
def synth_cache(tmp_path_factory) -> Path:
    """A cache folder holding the tiny world of :func:`tiny_overrides` (rendered once)."""
    from savo.config import load_config
    from savo.data.synthetic import ensure_synthetic_world

    cache = tmp_path_factory.mktemp("synth_cache")
    ensure_synthetic_world(load_config("cpu", tiny_overrides(cache)), progress=False)
    return cache


@pytest.fixture(scope="session")
def tiny(synth_cache) -> list[str]:
    return tiny_overrides(synth_cache)


@pytest.fixture(autouse=True)
def one_thread():
    """One intra-op thread: on a small shared CPU, two threads of tiny ops mostly wait on
    each other. Subprocesses get the same through OMP_NUM_THREADS (:func:`subprocess_env`)."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


