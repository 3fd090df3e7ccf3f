"""Helpers of the robustness tests (issue 13): a disk that fills up mid-write, and the check
that a command failed the way a user should see it (one line, exit 2, no traceback).

Importable from every test folder: ``tests/`` is on ``sys.path`` through ``tests/conftest.py``.
"""

from __future__ import annotations

import errno
import os
from pathlib import Path


class _FillingFile:
    """A file object whose writes fail with ENOSPC once ``budget`` bytes (or characters) went
    through: the part that still fits is written first, as a real full disk does."""

    def __init__(self, real, budget: int):
        self._real = real
        self._left = budget

    def write(self, data):
        if len(data) > self._left:
            if self._left > 0:
                self._real.write(data[: self._left])
                self._left = 0
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        self._left -= len(data)
        return self._real.write(data)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self._real.close()
        return False

    def __getattr__(self, name):
        return getattr(self._real, name)


def fill_disk(monkeypatch, name_part: str, budget: int = 1000) -> list[str]:
    """From now on, writes through ``os.fdopen`` (every writer of :mod:`savo.utils.atomic`) to
    files whose name contains ``name_part`` fail with ENOSPC after ``budget`` bytes. Returns the
    list of file names that were hit (filled as they are opened)."""
    real_fdopen = os.fdopen
    hits: list[str] = []

    def fdopen(fd, *args, **kwargs):
        f = real_fdopen(fd, *args, **kwargs)
        try:
            name = os.readlink(f"/proc/self/fd/{fd}")
        except OSError:
            return f
        if name_part in os.path.basename(name):
            hits.append(name)
            return _FillingFile(f, budget)
        return f

    monkeypatch.setattr(os, "fdopen", fdopen)
    return hits


def temporaries(folder: Path) -> list[Path]:
    """Hidden ``.NAME.XXXX.tmp`` files of atomic writes under ``folder``."""
    return sorted(Path(folder).rglob(".*.tmp"))


def user_error(err: str, *names: object) -> str:
    """Assert ``err`` (captured stderr) is one ``savo: error:`` line without a traceback that
    names each of ``names``; returns the line."""
    lines = [line for line in err.splitlines() if line.startswith("savo: error: ")]
    assert len(lines) == 1, err
    assert "Traceback" not in err, err
    for name in names:
        assert str(name) in lines[0], (name, lines[0])
    return lines[0]
