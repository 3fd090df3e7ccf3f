"""``savo demo``: render the synthetic world, train the full model on it within a time
budget, and evaluate it against honest baselines on held-out sequences.

- :func:`savo.demo.pipeline.run_demo` with :class:`~savo.demo.pipeline.DemoOptions`: the run;
- :mod:`savo.demo.baselines`: training-set mean depth, zero motion, constant velocity;
- :mod:`savo.demo.report`: ``report.md`` / ``report.json``, the verdict, the figures.
"""

from __future__ import annotations

__all__ = ["DemoOptions", "DemoResult", "DemoWorld", "run_demo"]


def __getattr__(name: str):
    if name in __all__:
        from savo.demo import pipeline

        return getattr(pipeline, name)
    raise AttributeError(f"module 'savo.demo' has no attribute {name!r}")
