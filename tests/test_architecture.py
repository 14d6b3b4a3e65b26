"""Imports flow one way: no cycle between modules, and no stage imports a later stage.

The stages and their order come from ``../shared/DESIGN.md``::

    maps < traffic < tasks < env < world_building < agents < study < {report, sumo_eval} < reproduce < cli

``config``, ``cache``, ``validation`` and ``processes`` (the process guard) may be imported from
anywhere. Every import of a ``unav_core`` module counts, wherever it is written (module level,
inside a function, or under ``TYPE_CHECKING``), so a function-local import cannot hide a cycle or a
backward dependency. Importing ``a.b.c`` also runs the package ``a.b``'s ``__init__``, so an import
from outside a package depends on that package's ``__init__`` as well. A registered entry point (a
string ``"unav_core.x.y:name"`` given as ``entry_point=`` or ``vector_entry_point=``, e.g. to
``gymnasium.register``) counts as an import of ``unav_core.x.y``: gymnasium imports it later.

Inside ``study`` the same rule holds between its sub-packages, by job::

    registry < grid < runs < estimate < analysis < experiments

The benchmark scripts (``benchmarks/*.py``, which import one another by module name:
``from machine import machine``) are in the cycle check too, and the machine probe and result
writing live in one leaf module, ``benchmarks/machine.py``, that imports no other script.
"""

from __future__ import annotations

import ast
from dataclasses import dataclass
from functools import cache
from pathlib import Path

import networkx as nx

PACKAGE = "unav_core"
ROOT = Path(__file__).resolve().parents[1] / PACKAGE
BENCHMARKS = ROOT.parent / "benchmarks"
BENCHMARK_LEAF = "machine"
"""The benchmarks' one module for the machine probe and result writing; it imports no other script."""

STAGE_RANK = {"maps": 0, "traffic": 1, "tasks": 2, "env": 3, "world_building": 4, "agents": 5, "study": 6,
              "report": 7, "sumo_eval": 7, "reproduce": 8, "cli": 9}
"""Position of each stage in the pipeline; a module may import only stages of lower rank or its own.
The command line (``cli`` and its ``cli_*`` helper modules) sits above ``reproduce``, which it runs."""

STUDY_STAGE_RANK = {"registry": 0, "grid": 1, "runs": 2, "estimate": 3, "analysis": 4, "experiments": 5}
"""Sub-stages of ``unav_core.study`` by job: what a run is (methods, deviations, spec, overrides) < running
many (store, driver, executors, versions) < one run (kinds, worlds, evaluation, health) < the training-time
estimate < statistics and aggregation < the notebooks' studies."""

ANYWHERE = {"config", "cache", "validation", "processes", "__init__"}
"""Top-level modules every stage may import (``unav_core/__init__`` holds no imports)."""

ENTRY_POINT_KEYWORDS = ("entry_point", "vector_entry_point")
"""Keyword arguments whose string value names a module that is imported later (gymnasium's)."""


@dataclass(frozen=True)
class Edge:
    """``importer`` imports ``imported`` (dotted module names) at ``line``."""

    importer: str
    imported: str
    line: int
    kind: str
    """``"module"`` (top level), ``"local"`` (inside a function or class), ``"type"`` (``TYPE_CHECKING``)
    or ``"entry_point"`` (a registered entry-point string)."""

    def __str__(self) -> str:
        return f"{self.importer}:{self.line} -> {self.imported} ({self.kind})"


def _module_name(path: Path) -> str:
    parts = path.relative_to(ROOT.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _is_package(name: str) -> bool:
    return (ROOT.parent / Path(*name.split(".")) / "__init__.py").exists()


def _resolve(importer: str, is_pkg: bool, node: ast.ImportFrom | ast.Import) -> list[str]:
    """The ``unav_core`` modules an import statement loads (names that are modules count as modules)."""
    if isinstance(node, ast.Import):
        bases = [a.name for a in node.names]
        return [b for b in bases if b.split(".")[0] == PACKAGE]
    if node.level:
        here = importer.split(".") if is_pkg else importer.split(".")[:-1]
        anchor = here[: len(here) - (node.level - 1)]
        base = ".".join([*anchor, *([node.module] if node.module else [])])
    else:
        base = node.module or ""
    if base.split(".")[0] != PACKAGE:
        return []
    out = [base]
    for alias in node.names:
        sub = f"{base}.{alias.name}"
        if _is_package(sub) or (ROOT.parent / Path(*sub.split("."))).with_suffix(".py").exists():
            out.append(sub)
    return out


def _kinds(tree: ast.Module) -> dict[int, str]:
    """Line of each import statement -> where it sits."""
    kinds: dict[int, str] = {}

    def visit(node: ast.AST, kind: str) -> None:
        for child in ast.iter_child_nodes(node):
            child_kind = kind
            if isinstance(child, ast.If) and "TYPE_CHECKING" in ast.unparse(child.test):
                child_kind = "type"
            elif isinstance(child, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef | ast.Lambda):
                child_kind = "local" if kind == "module" else kind
            if isinstance(child, ast.Import | ast.ImportFrom):
                kinds[child.lineno] = child_kind
            visit(child, child_kind)

    visit(tree, "module")
    return kinds


def _entry_points(tree: ast.Module) -> list[tuple[str, int]]:
    """``(module, line)`` of every ``unav_core`` entry-point string registered in ``tree``."""
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Call):
            for kw in node.keywords:
                value = kw.value
                if kw.arg in ENTRY_POINT_KEYWORDS and isinstance(value, ast.Constant) and isinstance(value.value, str):
                    module = value.value.split(":")[0]
                    if module.split(".")[0] == PACKAGE:
                        found.append((module, node.lineno))
    return found


def module_edges(importer: str, is_pkg: bool, tree: ast.Module) -> set[Edge]:
    """The edges of one module's source: its imports (with the packages they run) and its entry points."""
    edges: set[Edge] = set()
    kinds = _kinds(tree)
    targets = [(t, node.lineno, kinds[node.lineno]) for node in ast.walk(tree)
               if isinstance(node, ast.Import | ast.ImportFrom) for t in _resolve(importer, is_pkg, node)]
    targets += [(module, line, "entry_point") for module, line in _entry_points(tree)]
    for target, line, kind in targets:
        parts = target.split(".")
        # the packages above the target run first, unless the importer lives inside them
        chain = [".".join(parts[:i]) for i in range(2, len(parts))]
        for mod in [*chain, target]:
            if mod != importer and not (importer + ".").startswith(mod + "."):
                edges.add(Edge(importer, mod, line, kind))
    return edges


@cache
def import_edges() -> tuple[Edge, ...]:
    """Every import of a ``unav_core`` module by a ``unav_core`` module, with the packages it runs,
    and every registered entry point (read once per test session)."""
    edges: set[Edge] = set()
    for path in sorted(ROOT.rglob("*.py")):
        tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
        edges |= module_edges(_module_name(path), path.name == "__init__.py", tree)
    return tuple(sorted(edges, key=str))


def benchmark_edges() -> tuple[Edge, ...]:
    """Every import of one benchmark script by another, as ``benchmarks.<script>`` module names (the
    scripts run with ``benchmarks/`` on ``sys.path``, so they import one another by bare name)."""
    scripts = {p.stem for p in BENCHMARKS.glob("*.py")}
    edges: set[Edge] = set()
    for path in sorted(BENCHMARKS.glob("*.py")):
        tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
        kinds = _kinds(tree)
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                names = [a.name.split(".")[0] for a in node.names]
            elif isinstance(node, ast.ImportFrom) and not node.level and node.module:
                names = [node.module.split(".")[0]]
            else:
                continue
            edges |= {Edge(f"benchmarks.{path.stem}", f"benchmarks.{name}", node.lineno, kinds[node.lineno])
                      for name in names if name in scripts and name != path.stem}
    return tuple(sorted(edges, key=str))


def _stage(module: str) -> str:
    parts = module.split(".")
    top = parts[1] if len(parts) > 1 else "__init__"
    return "cli" if top.startswith("cli_") else top


def stage_violations(edges: tuple[Edge, ...] | list[Edge]) -> list[Edge]:
    """Edges from a stage to a later one (or to a peer stage of equal rank)."""
    bad = []
    for e in edges:
        src, dst = _stage(e.importer), _stage(e.imported)
        if dst in ANYWHERE or src == dst or src in ANYWHERE:
            continue
        if STAGE_RANK[dst] >= STAGE_RANK[src]:
            bad.append(e)
    return bad


def _study_stage(module: str) -> str | None:
    """The ``study`` sub-package ``module`` lives in (``None`` outside ``unav_core.study``'s sub-packages)."""
    parts = module.split(".")
    return parts[2] if len(parts) > 2 and parts[1] == "study" else None


def study_stage_violations(edges: tuple[Edge, ...] | list[Edge]) -> list[Edge]:
    """Edges from a ``study`` sub-package to a later one (or to a peer of equal rank)."""
    bad = []
    for e in edges:
        src, dst = _study_stage(e.importer), _study_stage(e.imported)
        if src is None or dst is None or src == dst:
            continue
        if STUDY_STAGE_RANK[dst] >= STUDY_STAGE_RANK[src]:
            bad.append(e)
    return bad


def cycles(edges: tuple[Edge, ...] | list[Edge]) -> list[tuple[str, ...]]:
    """Groups of modules that import each other (strongly connected components of size > 1)."""
    graph = nx.DiGraph((e.importer, e.imported) for e in edges)
    return sorted(tuple(sorted(c)) for c in nx.strongly_connected_components(graph) if len(c) > 1)


def test_every_module_is_on_a_stage():
    unplaced = {_stage(_module_name(p)) for p in ROOT.rglob("*.py")} - set(STAGE_RANK) - ANYWHERE
    assert not unplaced, f"modules on no stage (add them to STAGE_RANK or ANYWHERE): {sorted(unplaced)}"


def test_every_study_module_is_in_a_sub_package():
    study = ROOT / "study"
    loose = sorted(p.name for p in study.glob("*.py") if p.name != "__init__.py")
    assert not loose, f"modules directly in study/ (put each in its job's sub-package): {loose}"
    unplaced = {_study_stage(_module_name(p)) for p in study.rglob("*.py") if p.parent != study} - set(STUDY_STAGE_RANK)
    assert not unplaced, f"study sub-packages with no rank (add them to STUDY_STAGE_RANK): {sorted(unplaced)}"


def test_the_study_rule_catches_an_import_of_a_later_sub_package():
    backward = [Edge("unav_core.study.runs.kinds", "unav_core.study.analysis.stats", 1, "local")]
    assert study_stage_violations(backward) == backward
    forward = [Edge("unav_core.study.experiments.budget", "unav_core.study.runs.kinds", 1, "module"),
               Edge("unav_core.study.grid.runner", "unav_core.study.grid.executors", 2, "module"),
               Edge("unav_core.report.ladders", "unav_core.study.experiments.mechanisms", 3, "module")]
    assert study_stage_violations(forward) == []


def test_no_study_sub_package_imports_a_later_one():
    found = [str(e) for e in study_stage_violations(import_edges())]
    assert not found, "imports of a later study sub-package:\n" + "\n".join(found)


def test_the_scanner_sees_module_local_and_type_checking_imports():
    edges = {(e.importer, e.imported, e.kind) for e in import_edges()}
    # `from .tasksets import TaskSet` at the top of tasks/curriculum.py
    assert ("unav_core.tasks.curriculum", "unav_core.tasks.tasksets", "module") in edges
    # `from ..maps.graph import ...` also runs the maps package
    assert ("unav_core.tasks.tasksets", "unav_core.maps", "module") in edges
    # a package's own modules do not depend on its __init__
    assert not any(a.startswith("unav_core.tasks.") and b == "unav_core.tasks" for a, b, _ in edges)
    assert {"module", "local"} <= {kind for _, _, kind in edges}  # (no TYPE_CHECKING import is left in the tree)


def test_the_scanner_sees_registered_entry_points():
    source = ('import gymnasium as gym\n'
              'gym.register(id="X-v0", entry_point="unav_core.study.runs.worlds:make_env",\n'
              '             vector_entry_point="unav_core.env.gym_api:NavVectorEnv")\n')
    edges = module_edges("unav_core.env", True, ast.parse(source))
    assert {(e.imported, e.kind) for e in edges} == {
        ("unav_core.study", "entry_point"), ("unav_core.study.runs", "entry_point"),
        ("unav_core.study.runs.worlds", "entry_point"), ("unav_core.env.gym_api", "entry_point")}
    # an entry point into a later stage is a backward dependency like an import
    backward = stage_violations(sorted(edges, key=str))
    assert [e.imported for e in backward] == ["unav_core.study", "unav_core.study.runs", "unav_core.study.runs.worlds"]
    # the package's own registration is seen: it names the world-building stage, from that stage
    registering = (ROOT / "world_building.py").read_text(encoding="utf-8")
    assert {m for m, _ in _entry_points(ast.parse(registering))} == {"unav_core.world_building"}


def test_the_rules_catch_a_backward_import_and_a_cycle():
    backward = [Edge("unav_core.maps.graph", "unav_core.env.core", 1, "local")]
    assert stage_violations(backward) == backward
    loop = [Edge("unav_core.tasks.a", "unav_core.tasks.b", 1, "module"),
            Edge("unav_core.tasks.b", "unav_core.tasks.a", 9, "local")]
    assert cycles(loop) == [("unav_core.tasks.a", "unav_core.tasks.b")]
    forward = [Edge("unav_core.env.core", "unav_core.tasks.curriculum", 1, "module"),
               Edge("unav_core.env.core", "unav_core.config", 2, "module"),
               Edge("unav_core.maps.graph", "unav_core.cache", 3, "module")]
    assert stage_violations(forward) == [] and cycles(forward) == []


def test_no_stage_imports_a_later_stage():
    edges = import_edges()
    found = [str(e) for e in stage_violations(edges)]
    assert not found, "imports of a later stage:\n" + "\n".join(found)


def test_the_scanner_sees_the_benchmarks_imports_of_each_other():
    edges = {(e.importer, e.imported, e.kind) for e in benchmark_edges()}
    assert ("benchmarks.bench_train", "benchmarks.bench_population", "module") in edges
    assert ("benchmarks.bench_train", f"benchmarks.{BENCHMARK_LEAF}", "module") in edges


def test_every_benchmark_script_uses_the_one_machine_probe():
    leaf = f"benchmarks.{BENCHMARK_LEAF}"
    edges = benchmark_edges()
    assert not [str(e) for e in edges if e.importer == leaf], f"{leaf} must import no other benchmark script"
    scripts = {f"benchmarks.{p.stem}" for p in BENCHMARKS.glob("bench_*.py")}
    assert scripts and scripts == {e.importer for e in edges if e.imported == leaf}, "a script without the probe"
    copies = [p.name for p in sorted(BENCHMARKS.glob("bench_*.py"))
              if any(probe in p.read_text(encoding="utf-8") for probe in ("/proc/cpuinfo", '"rev-parse"'))]
    assert not copies, f"a copy of the machine probe (use {BENCHMARK_LEAF}.py): {copies}"


def test_no_import_cycle():
    found = cycles(import_edges() + benchmark_edges())
    assert not found, f"import cycles: {found}"
