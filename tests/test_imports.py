"""The package's imports flow one way: the paper's core never imports the guidance (planner) or the composition
that wires it in, config names the teachers without importing them, and no module imports itself back."""

import ast
import pathlib

from mjx_debris import config, planner

PACKAGE = pathlib.Path(config.__file__).parent
CORE = ("model", "kinematics", "controller", "tasks", "env", "networks", "td3", "replay", "training", "sharding",
        "checkpoint", "config", "scenes")
GUIDANCE = ("planner", "compose")


def package_imports() -> dict[str, set[str]]:
    """{module: the package modules it imports anywhere in its body (function bodies included)}."""
    graph = {}
    for path in PACKAGE.glob("*.py"):
        names = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("mjx_debris"):
                names |= {node.module.split(".")[1]} if "." in node.module else {a.name for a in node.names}
            elif isinstance(node, ast.Import):
                names |= {a.name.split(".")[1] for a in node.names if a.name.startswith("mjx_debris.")}
        graph[path.stem] = names & {p.stem for p in PACKAGE.glob("*.py")}
    return graph


def test_the_core_imports_no_guidance():
    graph = package_imports()
    for module in CORE:
        assert not graph[module] & set(GUIDANCE), (module, graph[module])


def test_no_import_cycle():
    graph = package_imports()

    def reaches(start, target, seen=()):
        return any(n == target or (n not in seen and reaches(n, target, seen + (n,))) for n in graph.get(start, ()))

    assert [m for m in graph if reaches(m, m)] == []


def test_config_names_the_planners_teachers():
    assert tuple(planner.TEACHERS) == config.TEACHERS
