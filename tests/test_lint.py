"""``ruff check src tests benchmarks`` passes (the rules are in pyproject.toml, [tool.ruff])."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def _ruff() -> list[str] | None:
    exe = shutil.which("ruff", path=str(Path(sys.executable).parent)) or shutil.which("ruff")
    if exe is not None:
        return [exe]
    try:
        import ruff  # noqa: F401  (the PyPI package: python -m ruff)
    except ImportError:
        return None
    return [sys.executable, "-m", "ruff"]


def _violations() -> list[dict]:
    ruff = _ruff()
    if ruff is None:
        pytest.skip("ruff is not installed (pip install -e '.[dev]' installs it)")
    proc = subprocess.run(
        [*ruff, "check", "--output-format", "json", "--no-cache", "src", "tests", "benchmarks"],
        cwd=REPO, capture_output=True, text=True,
    )
    if proc.returncode not in (0, 1):
        pytest.fail(f"ruff did not run: {proc.stderr.strip()[-2000:]}")
    return json.loads(proc.stdout or "[]")


def test_ruff_finds_nothing():
    found = _violations()
    lines = [
        f"{Path(v['filename']).resolve().relative_to(REPO).as_posix()}:{v['location']['row']}:"
        f"{v['location']['column']}: {v['code']} {v['message']}"
        for v in found
    ]
    assert not lines, "ruff check src tests benchmarks:\n" + "\n".join(sorted(lines))
