"""The examples in the docstrings of ``savo.geometry``, ``savo.losses``, ``savo.utils.shapes`` and
the depth and sequence models run and give what they show (``doctest``), so the documented
shapes and values stay true."""

from __future__ import annotations

import doctest
import importlib
import pkgutil

import pytest

OPTIONS = doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE


#: Every module whose docstrings carry examples; each must run at least one (a module that
#: ran none would pass with 0 of 0). ``savo.losses`` (the package) and
#: ``savo.losses.appearance`` have none: the package only re-exports, and the appearance
#: blend is checked against known values in tests/losses/.
MODULES = [
    "savo.geometry",
    "savo.geometry.alignment",
    "savo.geometry.camera",
    "savo.geometry.depth_fusion",
    "savo.geometry.epipolar",
    "savo.geometry.flow",
    "savo.geometry.lens",
    "savo.geometry.ground_plane",
    "savo.geometry.keyframes",
    "savo.geometry.precision",
    "savo.geometry.self_calibration",
    "savo.geometry.transforms",
    "savo.geometry.two_view",
    "savo.geometry.warp",
    "savo.losses.adversarial",
    "savo.losses.motion_smoothness",
    "savo.losses.no_slip",
    "savo.losses.smoothness",
    "savo.losses.ssim",
    "savo.losses.total",
    "savo.losses.trajectory_consistency",
    "savo.utils.shapes",
    "savo.data.targets",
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
    assert result.attempted > 0, f"{name} is listed in MODULES but runs no doctest example"
    assert result.failed == 0, f"{name}: {result.failed} of {result.attempted} doctest examples failed\n{report}"


def test_the_examples_run():
    """The examples of these functions are found (a docstring whose examples the finder did
    not see would not count in its module's total)."""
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


def test_every_module_with_examples_is_listed():
    """A module of these packages that gains examples joins MODULES (else they never run)."""
    import savo.geometry
    import savo.losses
    import savo.models
    import savo.utils

    unlisted = []
    for package in (savo.geometry, savo.losses, savo.models, savo.utils):
        names = [package.__name__] + [m.name for m in pkgutil.walk_packages(package.__path__, package.__name__ + ".")]
        unlisted += [n for n in names if n not in MODULES and _run(n)[0].attempted > 0]
    assert not unlisted, f"add to MODULES in {__name__}: {unlisted}"
