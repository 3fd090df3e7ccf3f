"""The examples in the docstrings of ``savo.geometry``, ``savo.losses``, ``savo.utils.shapes`` and
the depth and sequence models run and give what they show (``doctest``), so the documented
shapes and values stay true."""

from __future__ import annotations

import doctest
import importlib
import pkgutil

import pytest

import savo.geometry
import savo.losses

OPTIONS = doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE


def _modules(package) -> list[str]:
    """The package and every module under it."""
    return [package.__name__] + sorted(m.name for m in pkgutil.walk_packages(package.__path__, package.__name__ + "."))


MODULES = _modules(savo.geometry) + _modules(savo.losses) + [
    "savo.utils.shapes",
    "savo.models.depth_net",
    "savo.models.sequence_model",
]


def _run(name: str) -> tuple[doctest.TestResults, dict[str, int], str]:
    """(failed / attempted, examples per docstring, the failure report) of one module."""
    module = importlib.import_module(name)
    runner = doctest.DocTestRunner(optionflags=OPTIONS)
    report: list[str] = []
    examples: dict[str, int] = {}
    for test in doctest.DocTestFinder().find(module, name):
        if test.examples:
            examples[test.name] = len(test.examples)
            runner.run(test, out=report.append)
    return doctest.TestResults(runner.failures, runner.tries), examples, "".join(report)


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples_pass(name):
    result, _, report = _run(name)
    assert result.failed == 0, f"{name}: {result.failed} of {result.attempted} doctest examples failed\n{report}"


def test_the_examples_run():
    """The examples are found at all (a finder that silently saw nothing would pass above)."""
    examples: dict[str, int] = {}
    for name in MODULES:
        examples.update(_run(name)[1])
    for documented in (
        "savo.utils.shapes.check_shape",
        "savo.geometry.transforms.euler_to_matrix",
        "savo.geometry.transforms.pose_vec_to_mat",
        "savo.geometry.warp.inverse_warp",
        "savo.geometry.flow.chain_flows",
        "savo.losses.total.tc_weight",
        "savo.losses.total.ramp_weight",
    ):
        assert examples.get(documented, 0) > 0, f"no doctest example found in {documented}"
    assert sum(examples.values()) >= 20
