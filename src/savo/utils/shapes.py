"""One shape check for the tensors that geometry, losses and models take.

:func:`check_shape` compares a tensor's shape with a *spec*, a tuple whose entries are

- an ``int``: that exact size;
- a ``str`` (a name such as ``"B"``, ``"H"``): any size, bound on first sight in the optional
  ``dims`` dict, and compared with the bound size afterwards (in the same call or in later
  calls given the same dict), so "same B, H and W as ``src``" is one line per tensor;
- ``...`` (at most once): any number of dimensions (batch dimensions of any rank).

A mismatch raises ``ValueError`` naming the function, the argument, the expected shape (with
the sizes already bound written as numbers) and the shape received::

    func: name must have shape (B, 3, H, W), got (2, 4, 64, 96)

The module is plain Python on top of ``torch.Tensor.shape``; it never reads tensor values.
"""

from __future__ import annotations

from collections.abc import Sequence
from types import EllipsisType
from typing import Any

__all__ = ["check_shape", "format_spec", "ShapeSpec"]

#: A shape spec: sizes (int), names (str) and at most one ``...``.
ShapeSpec = Sequence[int | str | EllipsisType]


def format_spec(spec: ShapeSpec, dims: dict[str, int] | None = None) -> str:
    """The spec as the messages write it; names bound in ``dims`` are written as their size.

    >>> format_spec(("B", 3, "H", "W"))
    '(B, 3, H, W)'
    >>> format_spec((..., 4, 4))
    '(..., 4, 4)'
    >>> format_spec(("B", 1, "H", "W"), {"B": 2, "H": 64})
    '(2, 1, 64, W)'
    """
    dims = dims or {}
    parts = []
    for entry in spec:
        if entry is Ellipsis:
            parts.append("...")
        elif isinstance(entry, str):
            parts.append(str(dims[entry]) if entry in dims else entry)
        else:
            parts.append(str(int(entry)))
    return "(" + ", ".join(parts) + (",)" if len(parts) == 1 and parts[0] != "..." else ")")


def check_shape(
    name: str,
    tensor: Any,
    spec: ShapeSpec,
    func: str,
    dims: dict[str, int] | None = None,
    *,
    context: str = "",
) -> dict[str, int]:
    """Check ``tensor.shape`` against ``spec`` and bind its named dimensions.

    Args:
        name: the argument's name, for the message.
        tensor: the tensor to check; anything but a tensor (without ``shape`` and ``dim``: also
            a numpy array) fails the check and the message names its type.
        spec: sizes (int), names (str) and at most one ``...``, e.g. ``("B", 3, "H", "W")``
            or ``(..., 4, 4)``.
        func: the checking function's name, first in the message.
        dims: names bound so far (updated in place with the names of ``spec``); None: a
            new dict.
        context: text put after the expected shape in the message (e.g. ``" to match src"``).
    Returns:
        ``dims`` with the names of ``spec`` bound, so that later checks can pass it on.
    Raises:
        ValueError: ``"{func}: {name} must have shape {spec}{context}, got {shape}"``, the
        spec written with the names bound before this call as numbers.

    >>> import torch
    >>> dims = check_shape("src", torch.zeros(2, 3, 4, 5), ("B", "C", "H", "W"), "warp")
    >>> dims
    {'B': 2, 'C': 3, 'H': 4, 'W': 5}
    >>> _ = check_shape("T", torch.zeros(2, 4, 4), ("B", 4, 4), "warp", dims)
    >>> check_shape("depth", torch.zeros(2, 1, 4, 6), ("B", 1, "H", "W"), "warp", dims)
    Traceback (most recent call last):
    ...
    ValueError: warp: depth must have shape (2, 1, 4, 5), got (2, 1, 4, 6)
    >>> check_shape("R", torch.zeros(3, 3), (..., 3, 3), "f")
    {}
    """
    if dims is None:
        dims = {}
    before = dict(dims)
    shape = tuple(tensor.shape) if hasattr(tensor, "shape") and hasattr(tensor, "dim") else None  # a torch.Tensor
    if shape is None or not _matches(shape, spec, dims):
        dims.clear()
        dims.update(before)
        got = type(tensor).__name__ if shape is None else shape
        raise ValueError(f"{func}: {name} must have shape {format_spec(spec, before)}{context}, got {got}")
    return dims


def _matches(shape: tuple[int, ...], spec: ShapeSpec, dims: dict[str, int]) -> bool:
    """Whether ``shape`` fits ``spec``; binds the names of ``spec`` in ``dims`` on the way."""
    spec = tuple(spec)
    n_ellipsis = sum(1 for entry in spec if entry is Ellipsis)
    if n_ellipsis > 1:
        raise ValueError(f"check_shape: a spec holds at most one '...', got {format_spec(spec)}")
    if n_ellipsis:
        cut = spec.index(Ellipsis)
        head, tail = spec[:cut], spec[cut + 1 :]
        if len(shape) < len(head) + len(tail):
            return False
        pairs = list(zip(head, shape[: len(head)])) + list(zip(tail, shape[len(shape) - len(tail) :]))
    else:
        if len(shape) != len(spec):
            return False
        pairs = list(zip(spec, shape))
    for entry, size in pairs:
        if isinstance(entry, str):
            if dims.setdefault(entry, size) != size:
                return False
        elif size != entry:
            return False
    return True
