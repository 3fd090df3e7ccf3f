"""Atomic file writes: a reader never sees a half-written file, a killed run loses nothing.

Each writer writes to a temporary file in the destination folder, flushes it to
disk and renames it over the destination (``os.replace`` is atomic on POSIX and
Windows when both paths are on one filesystem).

A write that fails (a full disk, a read-only folder, a destination that is a folder)
removes its temporary file and raises :class:`savo.errors.DataError` naming the
destination; the previous file under that name, if any, is untouched. A process killed
mid-write (SIGKILL, power loss) leaves the previous file too, plus at most one hidden
``.NAME.XXXXXXXX.tmp`` beside it that nothing reads (:func:`remove_stale_temporaries`).
"""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
from pathlib import Path
from typing import IO, Any, Iterator

from savo.errors import DataError, SavoError


@contextlib.contextmanager
def atomic_open(
    path: str | Path, mode: str = "w", encoding: str | None = "utf-8", fsync: bool = True
) -> Iterator[IO]:
    """Open a temporary sibling of ``path`` for writing; rename it over ``path`` on success.

    ``fsync=False`` skips flushing to disk before the rename: still never a half-written file
    after a crash of the program, only after a power loss; for bulk outputs (rendered frames)
    where an fsync per file costs more than making it.
    """
    path = Path(path)
    if path.is_dir():
        raise DataError(path, "is a folder; expected the name of a file to write")
    blocker = next((p for p in path.parents if p.exists()), None)
    if blocker is not None and not blocker.is_dir():
        raise DataError(path, f"cannot write: {blocker} is a file, not a folder")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    except OSError as e:
        raise DataError(path, f"cannot write here ({_reason(e)})") from None
    binary = "b" in mode
    try:
        # mkstemp creates 0600 files; give outputs the permissions a plain open() would.
        os.fchmod(fd, 0o666 & ~_UMASK)
        with os.fdopen(fd, mode, encoding=None if binary else encoding) as f:
            yield f
            f.flush()
            if fsync:
                os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException as e:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        cause = None if isinstance(e, SavoError) else _os_error(e)
        if cause is not None:
            kept = "the previous file is unchanged" if path.exists() else "no file was written"
            raise DataError(path, f"cannot write ({_reason(cause)}); {kept}") from None
        raise


def _os_error(e: BaseException) -> OSError | None:
    """The OSError behind a failed write: ``e`` itself, or the one a RuntimeError was raised
    from (torch.save wraps a failed write of its zip writer so); None for anything else,
    which stays what it is (a programming error keeps its traceback)."""
    if isinstance(e, OSError):
        return e
    if isinstance(e, RuntimeError):
        inner = e.__cause__ or e.__context__
        if isinstance(inner, OSError):
            return inner
    return None


def _reason(e: OSError) -> str:
    return e.strerror or str(e) or type(e).__name__


def remove_stale_temporaries(folder: str | Path, names: tuple[str, ...] | None = None) -> list[Path]:
    """Delete the ``.NAME.XXXXXXXX.tmp`` files that writes killed mid-way left in ``folder``
    (only for the destination ``names`` given, or all). Call it only where no other process
    is writing into ``folder`` at the same time. Returns the files removed."""
    folder = Path(folder)
    removed = []
    if not folder.is_dir():
        return removed
    for p in folder.glob(".*.tmp"):
        stem = p.name[1:-4].rsplit(".", 1)[0]  # ".last.pt.abc123.tmp" -> "last.pt"
        if names is not None and not any(stem == n or (n.endswith("*") and stem.startswith(n[:-1])) for n in names):
            continue
        with contextlib.suppress(OSError):
            p.unlink()
            removed.append(p)
    return removed


def _read_umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


# Read once at import: os.umask() both reads and sets, so calling it per write would race
# with other threads.
_UMASK = _read_umask()


def atomic_write_text(path: str | Path, text: str) -> None:
    with atomic_open(path, "w") as f:
        f.write(text)


def atomic_write_bytes(path: str | Path, data: bytes, fsync: bool = True) -> None:
    with atomic_open(path, "wb", fsync=fsync) as f:
        f.write(data)


def atomic_write_json(path: str | Path, obj: Any, indent: int = 2) -> None:
    atomic_write_text(path, json.dumps(obj, indent=indent, sort_keys=False) + "\n")


def atomic_torch_save(obj: Any, path: str | Path) -> None:
    """``torch.save`` through a temporary file, so a crash mid-save keeps the old checkpoint."""
    import torch

    with atomic_open(path, "wb") as f:
        torch.save(obj, f)


def atomic_save_image(path: str | Path, array, fsync: bool = True, **imwrite_params) -> None:
    """Write an image with OpenCV atomically; the format follows the suffix of ``path``.

    ``array`` is HxW (grey or uint16) or HxWx3 in RGB order (converted to OpenCV's BGR).
    """
    import cv2
    import numpy as np

    path = Path(path)
    arr = np.asarray(array)
    if arr.ndim == 3 and arr.shape[2] == 3:
        arr = arr[:, :, ::-1]
    ok, buf = cv2.imencode(path.suffix, np.ascontiguousarray(arr), list(_flatten(imwrite_params)))
    if not ok:
        raise OSError(f"could not encode {path}")
    atomic_write_bytes(path, buf.tobytes(), fsync=fsync)


def _flatten(params: dict) -> Iterator[int]:
    for k, v in params.items():
        yield k
        yield v
