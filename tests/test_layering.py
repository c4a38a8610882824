"""Imports point one way: the statistics core needs neither game nor agents; stages in order.

Every module of ``sbi_churn`` (the folders ``sbi_churn/``, ``agents/`` installed as
``sbi_churn.agents`` and ``env/`` installed as ``sbi_churn.env``) is read with :mod:`ast`; every
import counts, the lazy ones inside functions included. The checks:

- The statistics core (every ``sbi_churn`` subpackage except ``env``, ``agents`` and ``cli``)
  imports neither ``sbi_churn.env`` nor ``sbi_churn.agents``.
- A core stage imports only earlier stages (and itself), in the order of :data:`STAGES`::

      parallel < tables < features < population < predictors < inference < plots
               < worlds, virtual_humans < studies < reports < cli

  ``parallel`` (worker processes, :mod:`sbi_churn.parallel`) comes first: it imports nothing
  of ``sbi_churn``, and any stage may share its work out over processes with it.
  ``plots`` comes right after ``inference`` because its figures take tables and ArviZ
  objects only, and both the benchmark's data card (``virtual_humans``) and the reports draw
  them. Stages of the same rank (``worlds``, ``virtual_humans``) do not import each other.
  The package root (``sbi_churn/__init__.py``, which re-exports the tables' readers) ranks with
  ``tables``'s users: any stage but ``parallel`` and ``tables`` may import it.
- ``sbi_churn.env`` imports nothing of ``sbi_churn`` but itself and ``sbi_churn.tables`` (its
  errors); ``sbi_churn.agents`` imports anything but ``sbi_churn.cli``; the CLI imports anything.
- No import cycles between modules: an import edge goes to the module named (``from pkg import
  sub`` to ``pkg.sub`` when ``sub`` is a module), and the graph of all edges has no cycle.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
#: Source folder -> the package it installs as (pyproject's package-dir).
FOLDERS = {"sbi_churn": "sbi_churn", "agents": "sbi_churn.agents", "env": "sbi_churn.env"}
#: The core's stages in data-flow order; a stage may import the stages before it.
STAGES: list[tuple[str, ...]] = [
    ("parallel",),
    ("tables",),
    ("features",),
    ("population",),
    ("predictors",),
    ("inference",),
    ("plots",),
    ("worlds", "virtual_humans"),
    ("studies",),
    ("reports",),
    ("cli",),
]
RANK = {stage: i for i, group in enumerate(STAGES) for stage in group}
ROOT = "sbi_churn"


def _modules() -> dict[str, tuple[Path, bool]]:
    """Module name -> (file, is a package)."""
    out = {}
    for folder, package in FOLDERS.items():
        for path in sorted((REPO / folder).rglob("*.py")):
            parts = list(path.relative_to(REPO / folder).with_suffix("").parts)
            is_package = parts[-1] == "__init__"
            if is_package:
                parts = parts[:-1]
            out[".".join([package, *parts])] = (path, is_package)
    return out


MODULES = _modules()


def _imports(name: str) -> list[tuple[str, int]]:
    """The modules ``name`` imports, with line numbers: (imported module, line)."""
    path, is_package = MODULES[name]
    here = name.split(".") if is_package else name.split(".")[:-1]
    edges = []
    tree = ast.parse(path.read_text(), str(path))
    # Imports under ``if TYPE_CHECKING:`` exist for type checkers only, never at run time.
    typing_only = {
        id(inner)
        for node in ast.walk(tree)
        if isinstance(node, ast.If) and ast.unparse(node.test).endswith("TYPE_CHECKING")
        for stmt in node.body
        for inner in ast.walk(stmt)
    }
    for node in ast.walk(tree):
        if id(node) in typing_only:
            continue
        if isinstance(node, ast.Import):
            edges += [(alias.name, node.lineno) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = here[: len(here) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            for alias in node.names:
                sub = f"{target}.{alias.name}"
                edges.append((sub if sub in MODULES else target, node.lineno))
    return [(target, line) for target, line in edges if target.split(".")[0] == ROOT]


GRAPH = {name: _imports(name) for name in MODULES}


def _stage(name: str) -> str:
    """``tables``, ``features``, ..., ``env``, ``agents``, or ``root`` for the package root."""
    parts = name.split(".")
    return parts[1] if len(parts) > 1 else "root"


def _where(name: str, line: int) -> str:
    return f"{MODULES[name][0].relative_to(REPO)}:{line}"


def test_every_core_module_belongs_to_a_stage():
    stray = sorted(
        name for name in MODULES if _stage(name) not in {*RANK, "root", "env", "agents", "data"}
    )
    assert not stray, f"add these modules' subpackage to STAGES: {stray}"


def test_statistics_core_imports_neither_game_nor_agents():
    bad = [
        f"{_where(name, line)} imports {target}"
        for name, edges in GRAPH.items()
        if (_stage(name) in RANK and _stage(name) != "cli") or _stage(name) == "root"
        for target, line in edges
        if _stage(target) in ("env", "agents")
    ]
    assert not bad, "the statistics core must not need the game or the agents:\n" + "\n".join(bad)


def _allowed(source: str, target: str) -> bool:
    s, t = _stage(source), _stage(target)
    if s in (t, "cli"):
        return True
    if s == "env":
        return t == "tables"
    if s == "agents":
        return t != "cli"
    if t == "root":
        return s not in ("parallel", "tables")
    if s == "root":
        return t == "tables"
    return t in RANK and RANK[t] < RANK[s]


def test_stages_import_only_earlier_stages():
    bad = [
        f"{_where(name, line)}: {_stage(name)} imports {target}"
        for name, edges in GRAPH.items()
        for target, line in edges
        if not _allowed(name, target)
    ]
    assert not bad, "imports against the stage order (see this file's docstring):\n" + "\n".join(
        bad
    )


def _cycle() -> list[str] | None:
    """One import cycle (a list of modules, first == last), or None."""
    state: dict[str, int] = {}  # 1 on the current path, 2 done
    path: list[str] = []

    def visit(name: str) -> list[str] | None:
        state[name] = 1
        path.append(name)
        for target, _ in GRAPH.get(name, []):
            if target not in GRAPH:
                continue
            if state.get(target) == 1:
                return [*path[path.index(target) :], target]
            if target not in state and (found := visit(target)):
                return found
        path.pop()
        state[name] = 2
        return None

    for name in sorted(GRAPH):
        if name not in state and (found := visit(name)):
            return found
    return None


def test_there_are_no_import_cycles():
    cycle = _cycle()
    assert cycle is None, "import cycle: " + " -> ".join(cycle)


@pytest.mark.parametrize("name", ["sbi_churn.tables", "sbi_churn.studies.reproduction"])
def test_the_import_graph_sees_the_modules(name):
    # Guards the checks above against passing vacuously (a wrong path finds no modules).
    assert name in GRAPH and MODULES[name][0].is_file()
