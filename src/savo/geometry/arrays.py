"""Shape and value checks of the numpy inputs of :mod:`savo.geometry`'s numpy functions
(the torch ones use :func:`savo.utils.shapes.check_shape`)."""

from __future__ import annotations

import numpy as np

__all__ = ["check_array", "check_pinhole_K"]


def check_array(name: str, a, spec: tuple, func: str, dims: dict | None = None) -> dict:
    """``a`` a numpy array of shape ``spec`` (ints, or names bound in ``dims``)."""
    dims = {} if dims is None else dims
    shape = getattr(a, "shape", None)
    ok = isinstance(a, np.ndarray) and len(shape) == len(spec)
    if ok:
        for s, n in zip(spec, shape):
            if isinstance(s, str):
                ok &= dims.setdefault(s, n) == n
            else:
                ok &= s == n
    if not ok:
        want = "(" + ", ".join(str(dims.get(s, s)) for s in spec) + ")"
        got = type(a).__name__ if shape is None else tuple(shape)
        raise ValueError(f"{func}: {name} must be a numpy array of shape {want}, got {got}")
    return dims


def check_pinhole_K(K, func: str) -> np.ndarray:
    """K as a float64 (3, 3) pinhole matrix; ValueError naming ``func`` otherwise."""
    K = np.asarray(K, dtype=np.float64)
    if (K.shape != (3, 3) or not np.all(np.isfinite(K)) or K[0, 0] <= 0 or K[1, 1] <= 0 or K[0, 1] != 0
            or not np.array_equal(K[2], [0.0, 0.0, 1.0]) or K[1, 0] != 0):
        raise ValueError(f"{func}: K must be a finite 3x3 pinhole matrix [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] with fx, fy > 0, "
                         f"got {K.tolist()}")
    return K
