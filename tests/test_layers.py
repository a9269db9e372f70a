"""The import rules of docs/architecture.md, checked on the source: every `offroad.X` import
(top level or inside a function) goes to the importer's own layer or a lower one, the packages'
import graph has no cycle, and the two modules said to stand alone do."""

from __future__ import annotations

import ast
from pathlib import Path

import offroad

ROOT = Path(offroad.__file__).parent

# Lowest first; a module may import its own layer and those below it.
LAYERS = [
    {"_planner", "planner"},
    {"config", "files", "vehicle", "legend"},
    {"perception", "mapping", "control", "sim"},
    {"vlm"},
    {"stack"},
    {"navigation"},
    {"example", "parallel", "viewer"},
    {"eval", "label", "ros", "demo"},
    {"bench"},
    {"paper"},
    {"cli"},
    {"__init__", "__main__"},
]


def imports(root: Path = ROOT) -> dict[str, set[str]]:
    """Each top-level module or package of offroad (the package at `root`) -> the others it
    imports."""
    deps: dict[str, set[str]] = {}
    for f in root.rglob("*.py"):
        top = f.relative_to(root).parts[0].removesuffix(".py")
        out = deps.setdefault(top, set())
        for node in ast.walk(ast.parse(f.read_text(), str(f))):
            if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
            elif isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            else:
                continue
            for n in names:
                parts = n.split(".")
                if parts[0] != "offroad" or len(parts) < 2:
                    continue
                if (root / parts[1]).is_dir() or (root / f"{parts[1]}.py").is_file():
                    out.add(parts[1])
        out.discard(top)
    return deps


def layer(name: str) -> int:
    for i, members in enumerate(LAYERS):
        if name in members:
            return i
    raise AssertionError(f"{name}: in no layer of LAYERS (add it where it belongs)")


def test_every_import_goes_down_or_across() -> None:
    bad = [
        f"{a} imports {b}"
        for a, targets in sorted(imports().items())
        for b in sorted(targets)
        if layer(b) > layer(a)
    ]
    assert not bad, bad


def test_the_packages_import_graph_has_no_cycle() -> None:
    deps = imports()
    state: dict[str, int] = {}

    def visit(n: str, path: list[str]) -> None:
        if state.get(n) == 1:
            raise AssertionError("import cycle: " + " -> ".join(path + [n]))
        if state.get(n) == 2:
            return
        state[n] = 1
        for m in sorted(deps.get(n, ())):
            visit(m, path + [n])
        state[n] = 2

    for n in sorted(deps):
        visit(n, [])


def test_the_modules_that_stand_alone() -> None:
    deps = imports()
    assert deps["parallel"] == set() and deps["legend"] == set()
    assert deps["sim"] <= {"planner", "vehicle"}
    assert deps["perception"] <= {"config", "files"}
    assert deps["vehicle"] <= {"planner"}


def test_the_checker_sees_lazy_and_package_imports(tmp_path: Path) -> None:
    (tmp_path / "sim").mkdir()
    (tmp_path / "stack.py").write_text("x = 1\n")
    (tmp_path / "config.py").write_text("x = 1\n")
    (tmp_path / "sim" / "world.py").write_text(
        "from offroad import config\n\ndef f():\n    from offroad.stack import x\n"
    )
    assert imports(tmp_path) == {"sim": {"config", "stack"}, "stack": set(), "config": set()}
