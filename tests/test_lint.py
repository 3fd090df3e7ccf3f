"""``ruff check src tests benchmarks`` passes (the rules are in pyproject.toml, [tool.ruff])."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from collections import Counter
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]

#: Known violations in files this change could not edit: ``(file, rule) -> count``. Remove an
#: entry once its file is fixed (the test then also fails while a fixed entry is still
#: listed, so the list only shrinks). `ruff check --fix FILE` fixes the I001 entries.
KNOWN_VIOLATIONS: dict[tuple[str, str], int] = {}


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


def _key(violation: dict) -> tuple[str, str]:
    return Path(violation["filename"]).resolve().relative_to(REPO).as_posix(), violation["code"]


def _counts(found: list[dict]) -> Counter:
    return Counter(_key(v) for v in found)


def test_ruff_finds_nothing_new():
    found = _violations()
    counts = _counts(found)
    new = [
        f"{_key(v)[0]}:{v['location']['row']}:{v['location']['column']}: {v['code']} {v['message']}"
        for v in found
        if counts[_key(v)] > KNOWN_VIOLATIONS.get(_key(v), 0)
    ]
    assert not new, "ruff check src tests benchmarks:\n" + "\n".join(sorted(new))


def test_known_violations_are_still_there():
    counts = _counts(_violations())
    fixed = sorted(k for k, n in KNOWN_VIOLATIONS.items() if counts[k] < n)
    assert not fixed, f"fixed: lower or remove these entries of KNOWN_VIOLATIONS in {Path(__file__).name}: {fixed}"
