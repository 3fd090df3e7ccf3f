"""Seeding, derived seeds and RNG state capture/restore for exact resume.

Checkpoints are loaded with ``torch.load(..., weights_only=True)``, which accepts only
tensors, dicts, lists, numbers, strings and None. The generator states of Python's
``random`` and of numpy's legacy global generator are therefore stored as int64 tensors
plus plain numbers (:func:`capture_rng_state` / :func:`restore_rng_state`).
"""

from __future__ import annotations

import os
import random
from typing import Any

import numpy as np
import torch

_MASK32 = 0xFFFFFFFF


def derive_seed(*parts: int) -> int:
    """A 31-bit seed that depends on every integer of ``parts`` (e.g. ``(seed, epoch)``).

    Built on numpy's SeedSequence, so nearby inputs give unrelated seeds and the value
    is stable across platforms and Python versions (unlike ``hash``).
    """
    words = [int(p) & _MASK32 for p in parts] + [len(parts)]
    return int(np.random.SeedSequence(words).generate_state(1, dtype=np.uint32)[0] & 0x7FFFFFFF)


def seed_everything(seed: int) -> None:
    """Seed Python's ``random``, numpy's global generator and torch (all devices)."""
    random.seed(seed)
    np.random.seed(seed & _MASK32)
    torch.manual_seed(seed)


def set_deterministic(enabled: bool) -> None:
    """Make torch pick deterministic kernels (``train.deterministic``) or the fastest ones.

    On CUDA, deterministic cuBLAS needs ``CUBLAS_WORKSPACE_CONFIG`` set before the first
    cuBLAS call; it is set here when absent.
    """
    if enabled:
        os.environ.setdefault("CUBLAS_WORKSPACE_CONFIG", ":4096:8")
    if torch.are_deterministic_algorithms_enabled() != enabled:
        # Only on a change: the call imports torch._inductor, seconds of start-up time.
        torch.use_deterministic_algorithms(enabled)
    torch.backends.cudnn.deterministic = enabled
    torch.backends.cudnn.benchmark = not enabled


def capture_rng_state() -> dict[str, Any]:
    """The state of every global RNG of this process, as checkpoint-safe values."""
    py_version, py_state, py_gauss = random.getstate()
    np_state = np.random.get_state(legacy=True)
    state: dict[str, Any] = {
        "python": {
            "version": int(py_version),
            "state": torch.tensor(py_state, dtype=torch.int64),
            "gauss_next": py_gauss,
        },
        "numpy": {
            "bit_generator": str(np_state[0]),
            "key": torch.from_numpy(np_state[1].astype(np.int64)),
            "pos": int(np_state[2]),
            "has_gauss": int(np_state[3]),
            "cached_gaussian": float(np_state[4]),
        },
        "torch": torch.get_rng_state(),
        "cuda": None,
    }
    if torch.cuda.is_available() and torch.cuda.is_initialized():
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state


def restore_rng_state(state: dict[str, Any]) -> None:
    """Inverse of :func:`capture_rng_state`."""
    py = state["python"]
    random.setstate((int(py["version"]), tuple(int(v) for v in py["state"].tolist()), py["gauss_next"]))
    nps = state["numpy"]
    np.random.set_state(
        (
            nps["bit_generator"],
            nps["key"].numpy().astype(np.uint32),
            int(nps["pos"]),
            int(nps["has_gauss"]),
            float(nps["cached_gaussian"]),
        )
    )
    torch.set_rng_state(state["torch"].cpu())
    cuda_states = state.get("cuda")
    if cuda_states is not None and torch.cuda.is_available():
        # A checkpoint from more GPUs than this machine has restores the ones that exist.
        for index, s in enumerate(cuda_states[: torch.cuda.device_count()]):
            torch.cuda.set_rng_state(s.cpu(), index)
