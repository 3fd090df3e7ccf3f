"""The ``savo`` command line: one module per command (:mod:`savo.cli.main` dispatches)."""

from __future__ import annotations

import os

#: libgomp's spin count (busy-wait iterations before a waiting thread sleeps) for the training
#: commands; libgomp's own default is 300000.
TRAINING_GOMP_SPINCOUNT = "100000"


def limit_openmp_spinning() -> None:
    """Before torch loads OpenMP: waiting threads spin briefly, then sleep (unless the user
    set ``OMP_WAIT_POLICY`` or ``GOMP_SPINCOUNT``). The training commands call it.

    Why not the extremes (measured on a 2-core CPU with ``benchmarks/train_step.py`` and
    ``savo train`` on the demo's world; README, "Benchmarks"):
    - sleeping at once (``OMP_WAIT_POLICY=PASSIVE``) wakes the threads for each of the
      thousands of small operations of a step: the CPU preset's step took 0.43 s, against
      0.25 s with a bounded spin;
    - libgomp's default spin (300000) and unbounded spinning starve the data worker that
      shares the cores (0.32 s a step with it, 0.28 s at this setting).
    On a CPU that other jobs keep busy, set ``OMP_WAIT_POLICY=PASSIVE``: with two trainings
    sharing the 2 cores, a step took 1.7 s with it and 2.6 s with the bounded spin.
    """
    if "OMP_WAIT_POLICY" not in os.environ:
        os.environ.setdefault("GOMP_SPINCOUNT", TRAINING_GOMP_SPINCOUNT)
