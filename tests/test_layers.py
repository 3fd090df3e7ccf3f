"""The import graph of savo: no cycles between modules, and no import from a lower layer into a
higher one (the layers are written down in docs/layers.md).

Every module under src/savo is parsed with ``ast``; every ``import`` / ``from ... import``
of a savo module counts, at the top of a module or inside a function (a lazy import is
still a dependency, it is only paid for later), under ``if TYPE_CHECKING:`` too. Imports
through ``importlib.import_module`` with a computed name (the CLI's commands, the lazy
re-exports of ``savo.eval`` / ``savo.infer``) are not seen; they stay inside one package.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from collections import defaultdict
from pathlib import Path

SRC = Path(__file__).resolve().parents[1] / "src"
PACKAGE = SRC / "savo"

#: The layers, lowest first. A module may import modules of its own layer and of the layers
#: below it, never of a layer above. "Packages" are the subpackages of savo and its top-level
#: modules (``savo.config`` is ``config``); ``savo`` is the package's own ``__init__``.
LAYERS: list[tuple[str, ...]] = [
    ("errors", "version"),  # user-facing exceptions; the version string
    ("utils",),  # atomic file writes, the shape check
    ("io", "geometry", "weights"),  # file formats; batched 3-D geometry; the shipped weights
    ("config",),  # the Config dataclasses, presets, overrides
    ("models", "losses", "synth"),  # networks; loss terms; the synthetic world
    ("checkpoint_io",),  # reading checkpoints: a model built from its stored config
    ("data",),  # datasets, augmentation, optical flow and its cache, savo prepare
    ("eval",),  # metrics and protocols, ground truth, plots, tables
    ("train",),  # the training run (validation uses eval's metrics), writing checkpoints
    ("infer",),  # the online engine, export, test-time adaptation (uses train)
    ("demo",),  # the demo and ablation pipelines
    ("savo",),  # the package facade (savo.Odometry, savo.__version__)
    ("cli", "__main__"),  # one module per subcommand
]

RANK = {pkg: i for i, layer in enumerate(LAYERS) for pkg in layer}


def _modules() -> dict[str, tuple[Path, bool]]:
    mods = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        parts = list(path.relative_to(SRC).with_suffix("").parts)
        is_pkg = parts[-1] == "__init__"
        if is_pkg:
            parts = parts[:-1]
        mods[".".join(parts)] = (path, is_pkg)
    return mods


MODULES = _modules()


def _targets(module: str, is_pkg: bool, node: ast.Import | ast.ImportFrom) -> list[str]:
    """The savo modules an import statement loads (``from pkg import mod`` names ``pkg.mod``)."""
    if isinstance(node, ast.Import):
        return [a.name for a in node.names if a.name == "savo" or a.name.startswith("savo.")]
    if node.level:
        base = module.split(".") if is_pkg else module.split(".")[:-1]
        base = base[: len(base) - (node.level - 1)]
        source = ".".join(base + ([node.module] if node.module else []))
    else:
        source = node.module or ""
    if not (source == "savo" or source.startswith("savo.")):
        return []
    return [f"{source}.{a.name}" if f"{source}.{a.name}" in MODULES else source for a in node.names]


def _graph() -> dict[str, dict[str, int]]:
    """module -> {imported savo module: line of the first such import}."""
    graph: dict[str, dict[str, int]] = defaultdict(dict)
    for module, (path, is_pkg) in MODULES.items():
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), filename=str(path))):
            if isinstance(node, (ast.Import, ast.ImportFrom)):
                for target in _targets(module, is_pkg, node):
                    if target != module:
                        graph[module].setdefault(target, node.lineno)
        graph.setdefault(module, {})
    return graph


def package_of(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "savo"


def _cycles(graph: dict[str, dict[str, int]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan), each as a cycle."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []
    counter = [0]

    def visit(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on_stack.add(v)
        for w in graph.get(v, {}):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    sys.setrecursionlimit(max(sys.getrecursionlimit(), 10_000))
    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def _where(graph, a: str, b: str) -> str:
    return f"{MODULES[a][0].relative_to(SRC.parent)}:{graph[a][b]}: {a} imports {b}"


def _upward(graph) -> dict[tuple[str, str], str]:
    bad = {}
    for a, targets in graph.items():
        for b in targets:
            pa, pb = package_of(a), package_of(b)
            if pa != pb and RANK[pb] > RANK[pa]:
                bad[(a, b)] = (
                    f"{_where(graph, a, b)} (layer of {pa!r} is {RANK[pa]}, of {pb!r} {RANK[pb]}: "
                    "an import into a higher layer)"
                )
    return bad


def test_every_package_has_a_layer():
    missing = sorted({package_of(m) for m in MODULES} - set(RANK))
    assert not missing, f"add these packages to LAYERS (and docs/layers.md): {missing}"


def test_no_import_cycles_between_modules():
    graph = _graph()
    cycles = _cycles(graph)
    lines = []
    for component in cycles:
        members = set(component)
        lines += [_where(graph, a, b) for a in component for b in graph[a] if b in members]
    assert not cycles, "import cycles:\n" + "\n".join(lines)


def test_no_cycles_between_packages():
    graph = _graph()
    packages: dict[str, dict[str, int]] = defaultdict(dict)
    for a, targets in graph.items():
        for b in targets:
            if package_of(a) != package_of(b):
                packages[package_of(a)].setdefault(package_of(b), 0)
    assert not _cycles(packages), f"packages importing each other: {_cycles(packages)}"


def test_no_import_from_a_lower_layer_into_a_higher_one():
    bad = _upward(_graph())
    assert not bad, "imports against the layer order (docs/layers.md):\n" + "\n".join(sorted(bad.values()))


def test_the_resolver_sees_lazy_and_relative_imports():
    graph = _graph()
    # A function-level import (savo.geometry loads torch, so the eval metrics import it on use).
    assert "savo.geometry.alignment" in graph["savo.eval.kitti_odometry_metrics"]
    # ``from savo.infer.stream import writers`` is the module savo.infer.stream.writers.
    assert "savo.infer.stream.writers" in graph["savo.infer.stream.run"]


def test_light_modules_do_not_load_torch():
    """The CLI parses its arguments, and the eval and io modules load, without torch (the
    lazy imports that keep it so are commented where they are)."""
    light = ["savo", "savo.cli.main", "savo.config", "savo.eval.pose_metrics", "savo.eval.depth_metrics",
             "savo.eval.velodyne", "savo.io.velodyne", "savo.infer.stream.run", "savo.infer.evaluation", "savo.infer.stream.writers"]
    code = (
        "import importlib, sys\n"
        f"for m in {light!r}: importlib.import_module(m)\n"
        "from savo.cli.main import build_parser\n"
        "build_parser()\n"
        "print(sorted(k for k in ('torch', 'cv2', 'matplotlib') if k in sys.modules))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"
