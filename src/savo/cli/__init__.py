"""The ``savo`` command line: one module per command (:mod:`savo.cli.main` dispatches)."""

from __future__ import annotations

import os


def sleep_idle_openmp_threads() -> None:
    """Before torch loads OpenMP: waiting threads sleep instead of spinning (unless the user
    set ``OMP_WAIT_POLICY``). With data workers, a flow thread or anything else on the same
    few cores, spinning threads starve each other: a CPU training step measured 9x slower,
    inference 50x slower, on 2 busy cores without this. The training commands call it."""
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
