"""Imports run one way: the package's layers, checked on the source (an AST test).

Layers, bottom to top; a module may import its own unit, any lower layer, and within a layer
only what the rules below allow:

0. **bottom**: ``hsslam`` (the package itself, kept import-light), ``hsslam.errors``,
   ``hsslam.records``, ``hsslam.geometry``, ``hsslam.config``, ``hsslam.safeio``,
   ``hsslam.robot.records``. They import only one another.
1. **core**: ``world``, ``gvg``, ``robot``, ``odometry`` (the SLAM's odometry model: it
   re-integrates encoders with the robot's kinematics), ``calibrate``, ``backend``,
   ``associate``, ``explore``, ``logs`` (it serialises the bottom-layer robot records). Among
   themselves only along :data:`CORE_DEPS`, which is acyclic: gvg uses world; robot uses world
   and gvg (the simulator follows GVG edges); odometry and calibrate use robot; associate uses
   backend. ``explore`` and ``associate`` never import ``gvg``; the two ground-truth
   harnesses in explore (:data:`GROUND_TRUTH_HARNESSES`) may.
2. **the SLAM**: ``hsslam.slam`` and ``hsslam.slam.*``. It imports no ground truth
   (:func:`is_ground_truth`: world, gvg, eval and the harnesses), and nothing above it.
3. **harness**: ``pipeline``, ``eval``, ``plot``, ``progress``, ``outdir``, ``scene``; they
   may import one another.
4. **command line**: ``cli``, ``__main__``.

Every import counts, including those inside functions and under ``TYPE_CHECKING``. A unit is
``hsslam.<first name>`` (``hsslam.gvg`` for ``hsslam.gvg.extract``), except the bottom
modules, which are units of their own. A module in no layer is itself a violation, so a new
top-level module must be placed here.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path

import networkx as nx

from .helpers import ROOT

PACKAGE = ROOT / "hsslam"

BOTTOM = frozenset(
    {
        "hsslam",
        "hsslam.errors",
        "hsslam.records",
        "hsslam.geometry",
        "hsslam.config",
        "hsslam.safeio",
        "hsslam.robot.records",
    }
)

#: Core unit -> the core units it may import.
CORE_DEPS: Mapping[str, frozenset[str]] = {
    "hsslam.world": frozenset(),
    "hsslam.gvg": frozenset({"hsslam.world"}),
    "hsslam.robot": frozenset({"hsslam.world", "hsslam.gvg"}),
    "hsslam.odometry": frozenset({"hsslam.robot"}),
    "hsslam.calibrate": frozenset({"hsslam.robot"}),
    "hsslam.backend": frozenset(),
    "hsslam.associate": frozenset({"hsslam.backend"}),
    "hsslam.explore": frozenset(),
    "hsslam.logs": frozenset(),
}

#: Modules of explore that run strategies on, or build, a ground-truth GVG (tests, benchmarks).
GROUND_TRUTH_HARNESSES: Mapping[str, frozenset[str]] = {
    "hsslam.explore.oracle": frozenset({"hsslam.gvg"}),
    "hsslam.explore.synthetic": frozenset({"hsslam.gvg"}),
}

SLAM = "hsslam.slam"
HARNESS = frozenset(
    {
        "hsslam.pipeline",
        "hsslam.eval",
        "hsslam.plot",
        "hsslam.progress",
        "hsslam.outdir",
        "hsslam.scene",
    }
)
CLI = frozenset({"hsslam.cli", "hsslam.__main__"})

#: Violations tolerated for now (none: the SLAM's rewrite removed the last one). The test
#: fails both when a new violation appears and when one of these disappears.
KNOWN_VIOLATIONS_TO_REMOVE: frozenset[tuple[str, str]] = frozenset()

#: Exception classes still defined outside hsslam.errors (none).
KNOWN_ERRORS_OUTSIDE: frozenset[tuple[str, str]] = frozenset()


@dataclass(frozen=True, order=True)
class Violation:
    importer: str
    imported: str
    rule: str

    def __str__(self) -> str:
        return f"{self.importer} -> {self.imported}: {self.rule}"


def unit(module: str) -> str:
    """The rule unit of a module: a bottom module itself, else ``hsslam.<first name>``."""
    if module in BOTTOM:
        return module
    return ".".join(module.split(".")[:2])


def layer(module: str) -> int | None:
    """Layer 0-4 of a module, ``None`` if it is in none."""
    u = unit(module)
    if u in BOTTOM:
        return 0
    if u in CORE_DEPS:
        return 1
    if u == SLAM:
        return 2
    if u in HARNESS:
        return 3
    if u in CLI:
        return 4
    return None


def is_ground_truth(module: str) -> bool:
    """World, GVG, the metrics against them and the harnesses that drive a true GVG."""
    return (
        unit(module) in {"hsslam.world", "hsslam.gvg", "hsslam.eval"}
        or module in GROUND_TRUTH_HARNESSES
    )


def check_edge(importer: str, imported: str) -> str | None:
    """The rule ``importer -> imported`` breaks, or ``None``."""
    a, b = layer(importer), layer(imported)
    if a is None:
        return "importer is in no layer (place it in tests/test_layers.py)"
    if b is None:
        return "imported module is in no layer (place it in tests/test_layers.py)"
    ua, ub = unit(importer), unit(imported)
    if a == 2 and is_ground_truth(imported):
        return "the SLAM imports no ground truth (world, gvg, eval, explore harnesses)"
    if ua == ub:
        return None
    if b > a:
        return f"imports upward (layer {a} -> layer {b})"
    if a == b == 1:
        allowed = CORE_DEPS[ua] | GROUND_TRUTH_HARNESSES.get(importer, frozenset())
        if ub not in allowed:
            return f"core units import each other only along CORE_DEPS ({ua} may not use {ub})"
    return None


def violations(graph: Mapping[str, Iterable[str]]) -> set[Violation]:
    """Every edge of ``graph`` (module -> modules it imports) that breaks a rule."""
    found = set()
    for importer, imported in graph.items():
        for target in imported:
            rule = check_edge(importer, target)
            if rule is not None:
                found.add(Violation(importer, target, rule))
    return found


def module_name(path: Path, package: Path) -> str:
    rel = path.relative_to(package.parent).with_suffix("")
    parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
    return ".".join(parts)


def imports_of(tree: ast.AST, module: str, is_package: bool, known: frozenset[str]) -> set[str]:
    """The hsslam modules a module's source imports, anywhere in it, relative ones resolved.

    ``from X import y`` counts as ``X.y`` when that is a module in ``known``, else as ``X``.
    """
    package = module if is_package else module.rpartition(".")[0]
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)]
                source = ".".join([*base, node.module] if node.module else base)
            else:
                source = node.module or ""
            for alias in node.names:
                sub = f"{source}.{alias.name}"
                found.add(sub if sub in known else source)
    return {m for m in found if m == "hsslam" or m.startswith("hsslam.")}


def _sources() -> dict[str, Path]:
    return {module_name(p, PACKAGE): p for p in sorted(PACKAGE.rglob("*.py"))}


def import_graph() -> dict[str, set[str]]:
    """Module -> hsslam modules it imports, for every module under ``hsslam/``."""
    sources = _sources()
    known = frozenset(sources)
    return {
        name: imports_of(
            ast.parse(path.read_text(), str(path)), name, path.stem == "__init__", known
        )
        for name, path in sources.items()
    }


# ------------------------------------------------------------------------------ the package


def test_imports_run_one_way():
    found = violations(import_graph())
    known = {(v.importer, v.imported) for v in found}
    new = sorted(v for v in found if (v.importer, v.imported) not in KNOWN_VIOLATIONS_TO_REMOVE)
    gone = sorted(KNOWN_VIOLATIONS_TO_REMOVE - known)
    message = "\n".join(
        [
            *(f"new violation: {v}" for v in new),
            *(f"fixed, remove from KNOWN_VIOLATIONS_TO_REMOVE: {a} -> {b}" for a, b in gone),
        ]
    )
    assert known == set(KNOWN_VIOLATIONS_TO_REMOVE), message


def test_core_dependencies_are_acyclic_and_keep_gvg_out_of_explore_and_associate():
    g = nx.DiGraph([(u, d) for u, deps in CORE_DEPS.items() for d in deps])
    g.add_nodes_from(CORE_DEPS)
    assert nx.is_directed_acyclic_graph(g)
    for u in ("hsslam.explore", "hsslam.associate"):
        assert "hsslam.gvg" not in nx.descendants(g, u)
    assert set(GROUND_TRUTH_HARNESSES) <= set(import_graph())


def test_every_module_is_in_a_layer():
    assert [m for m in import_graph() if layer(m) is None] == []


def test_exception_classes_live_in_errors():
    """Public exception classes are defined in hsslam.errors (private control flow aside)."""
    outside = set()
    for name, path in _sources().items():
        if name == "hsslam.errors":
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ClassDef) and not node.name.startswith("_"):
                bases = {getattr(b, "id", getattr(b, "attr", "")) for b in node.bases}
                if any(b.endswith(("Error", "Exception")) for b in bases):
                    outside.add((name, node.name))
    assert outside == set(KNOWN_ERRORS_OUTSIDE)


def _loaded_after(statement: str) -> set[str]:
    names = "' '.join(m for m in sys.modules if m.split('.')[0] == 'hsslam')"
    code = f"import sys; {statement}; print({names})"
    out = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True
    )
    return set(out.stdout.split())


def test_package_import_is_light():
    assert _loaded_after("import hsslam") == {"hsslam", "hsslam.errors"}


def test_explore_package_does_not_load_the_ground_truth_gvg():
    loaded = _loaded_after("import hsslam.explore")
    assert "hsslam.explore.belief" in loaded
    assert not {m for m in loaded if is_ground_truth(m)}


# ------------------------------------------------------------------------------ the checker


def test_checker_catches_each_rule():
    graph = {
        "hsslam.slam.frontend": {"hsslam.gvg.graph", "hsslam.eval.metrics", "hsslam.backend"},
        "hsslam.slam": {"hsslam.explore.oracle", "hsslam.slam.frontend", "hsslam.records"},
        "hsslam.explore.belief": {"hsslam.gvg.graph", "hsslam.records"},
        "hsslam.explore.oracle": {"hsslam.gvg.graph", "hsslam.explore.belief"},
        "hsslam.associate.mlda": {"hsslam.gvg", "hsslam.backend.gate", "hsslam.robot.records"},
        "hsslam.errors": {"hsslam.cli"},
        "hsslam.robot.records": {"hsslam.robot.kinematics"},
        "hsslam.gvg.extract": {"hsslam.robot.sensor", "hsslam.world.grid"},
        "hsslam.backend.gate": {"hsslam.slam"},
        "hsslam.eval.sweep": {"hsslam.pipeline", "hsslam.slam", "hsslam.gvg"},
        "hsslam.cli": {"hsslam.eval.sweep", "hsslam.world"},
        "hsslam.newthing": {"hsslam.errors"},
    }
    got = {(v.importer, v.imported): v.rule for v in violations(graph)}
    assert set(got) == {
        ("hsslam.slam.frontend", "hsslam.gvg.graph"),
        ("hsslam.slam.frontend", "hsslam.eval.metrics"),
        ("hsslam.slam", "hsslam.explore.oracle"),
        ("hsslam.explore.belief", "hsslam.gvg.graph"),
        ("hsslam.associate.mlda", "hsslam.gvg"),
        ("hsslam.errors", "hsslam.cli"),
        ("hsslam.robot.records", "hsslam.robot.kinematics"),
        ("hsslam.gvg.extract", "hsslam.robot.sensor"),
        ("hsslam.backend.gate", "hsslam.slam"),
        ("hsslam.newthing", "hsslam.errors"),
    }
    assert "ground truth" in got[("hsslam.slam.frontend", "hsslam.gvg.graph")]
    assert "ground truth" in got[("hsslam.slam.frontend", "hsslam.eval.metrics")]
    assert "CORE_DEPS" in got[("hsslam.explore.belief", "hsslam.gvg.graph")]
    assert "upward (layer 0 -> layer 4)" in got[("hsslam.errors", "hsslam.cli")]
    assert "upward (layer 0 -> layer 1)" in got[("hsslam.robot.records", "hsslam.robot.kinematics")]
    assert "in no layer" in got[("hsslam.newthing", "hsslam.errors")]


def test_import_resolution_covers_relative_and_local_imports():
    source = """
from . import belief
from .strategies import make_strategy
from ..gvg.graph import GVG
import hsslam.records
import numpy as np

def f():
    from hsslam.backend import gate, PoseGraph
    from ... import outside
"""
    known = frozenset(
        {
            "hsslam.explore.belief",
            "hsslam.explore.strategies",
            "hsslam.gvg.graph",
            "hsslam.backend.gate",
        }
    )
    got = imports_of(ast.parse(source), "hsslam.explore.oracle", False, known)
    assert got == {
        "hsslam.explore.belief",
        "hsslam.explore.strategies",
        "hsslam.gvg.graph",
        "hsslam.records",
        "hsslam.backend.gate",
        "hsslam.backend",
    }
    as_package = imports_of(
        ast.parse("from .belief import MapBelief"), "hsslam.explore", True, known
    )
    assert as_package == {"hsslam.explore.belief"}
