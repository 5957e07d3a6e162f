"""The package's shape: modules of a readable size, imports that point only downward, and
no circle of imports anywhere (inside a package too, type-only imports included).

All read the source with ``ast`` (nothing is imported), so they hold for any working
directory and need none of the optional dependencies.
"""

from __future__ import annotations

import ast
from functools import cache
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "src" / "rlmpc"
MODULES = sorted(PACKAGE.rglob("*.py"))

MAX_LINES = 650

# Modules allowed beyond MAX_LINES: none today. An exception would be named here with its
# reason; a module that is no longer too long must leave the list (the test says so).
TOO_LONG_TODAY: frozenset[str] = frozenset()

# The layers from the bottom up, as today's imports order them: a module imports from its
# own layer or from a lower one. The base holds what every layer uses (the checks, the
# errors, the limits, the affine kernels); the command line and the package's exports sit
# on top. The MuJoCo robot is a plant (it needs only the model) that studies run, and the
# benchmarks time the exported C step: hence robots below studies and export below bench.
LAYERS: tuple[tuple[str, ...], ...] = (
    ("_native", "errors", "limits", "_checks", "affine", "files"),
    ("model",),
    ("sets",),
    ("control",),
    ("robots",),
    ("studies",),
    ("export",),
    ("bench",),
    ("ros",),
    ("gym",),
    ("cli", "cli_arguments", "__main__", "__init__"),
)
LEVEL = {name: level for level, names in enumerate(LAYERS) for name in names}

# The imports that point up a layer today, as (importing file, imported module). The list
# may only shrink, as TOO_LONG_TODAY.
UPWARD_TODAY = frozenset({
    ("model/plant.py", "sets.zonotope"),  # a linear plant draws its disturbances in D
    ("model/problem.py", "sets.zonotope"),  # the problem holds D, E and U as zonotopes
})


# Import circles today, as the set of their modules, with the reason; the list may only
# shrink, as TOO_LONG_TODAY.
CIRCLES_TODAY: dict[frozenset[str], str] = {}


def _relative(path: Path, root: Path = PACKAGE) -> str:
    return path.relative_to(root).as_posix()


def _dotted(path: Path, root: Path = PACKAGE) -> str:
    """The module's name under rlmpc ("" for the package itself)."""
    parts = path.relative_to(root).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


@cache
def _known(root: Path) -> frozenset[str]:
    return frozenset(_dotted(module, root) for module in root.rglob("*.py"))


def _imports(path: Path, top_level_only: bool = False,
             root: Path = PACKAGE) -> list[tuple[int, str]]:
    """(line, imported rlmpc module) of every import in ``path``; "" is the package itself.

    ``from .x import f`` imports the module x (the longest prefix that is a module of
    ``root``). With ``top_level_only``, only the statements that run when the module is
    imported (its body, not its functions; an ``if TYPE_CHECKING`` block never runs).
    """
    known = _known(root)

    def module(name: str) -> str:
        while name and name not in known:
            name = name.rpartition(".")[0]
        return name

    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    dotted = _dotted(path, root)
    package = dotted.split(".") if path.name == "__init__.py" else dotted.split(".")[:-1]
    package = [p for p in package if p]
    nodes = tree.body if top_level_only else list(ast.walk(tree))
    found: list[tuple[int, str]] = []
    for node in nodes:
        names: list[str] = []
        if isinstance(node, ast.ImportFrom) and node.level:
            if node.level - 1 > len(package):
                raise AssertionError(f"{_relative(path, root)}:{node.lineno}: imports above "
                                     "rlmpc")
            base = package[:len(package) - (node.level - 1)]
            if node.module:
                names = [".".join([*base, node.module])]
            else:  # from . import x: x is a module, or a name of the package itself
                names = [".".join([*base, alias.name]) for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module \
                and node.module.split(".")[0] == "rlmpc":
            names = [node.module.partition(".")[2]]
        elif isinstance(node, ast.Import):
            names = [alias.name.partition(".")[2] for alias in node.names
                     if alias.name.split(".")[0] == "rlmpc"]
        found += [(node.lineno, module(name)) for name in names]
    return found


def _layer(module: str) -> str:
    return module.split(".")[0] if module else "__init__"


def test_every_module_has_a_layer() -> None:
    missing = sorted({_layer(_dotted(path)) for path in MODULES} - set(LEVEL))
    assert not missing, f"add {missing} to LAYERS, above what they import"


def test_no_module_is_longer_than_the_limit() -> None:
    lengths = {_relative(path): len(path.read_text(encoding="utf-8").splitlines())
               for path in MODULES}
    too_long = {name for name, lines in lengths.items() if lines > MAX_LINES}
    new = sorted(too_long - TOO_LONG_TODAY)
    assert not new, ("modules over "
                     f"{MAX_LINES} lines: {', '.join(f'{n} ({lengths[n]})' for n in new)}; "
                     "split them by what they hold")
    split = sorted(TOO_LONG_TODAY - too_long)
    assert not split, (f"{', '.join(split)} no longer exceed {MAX_LINES} lines (or are gone): "
                       "remove them from TOO_LONG_TODAY")


def test_imports_point_to_the_same_or_a_lower_layer() -> None:
    upward: dict[tuple[str, str], str] = {}
    for path in MODULES:
        here = _layer(_dotted(path))
        for line, module in _imports(path):
            if LEVEL[_layer(module)] > LEVEL[here]:
                upward[(_relative(path), module)] = f"{_relative(path)}:{line} imports {module}"
    new = sorted(text for key, text in upward.items() if key not in UPWARD_TODAY)
    assert not new, "imports that point up a layer: " + "; ".join(new)
    gone = sorted(f"{path} -> {module}" for path, module in UPWARD_TODAY - set(upward))
    assert not gone, f"no longer imported upward: {', '.join(gone)}; remove from UPWARD_TODAY"


def test_no_module_imports_itself_back_at_import_time() -> None:
    """The graph of what each module imports when it is imported has no cycle."""
    graph = {_dotted(path): {m for _, m in _imports(path, top_level_only=True)}
             for path in MODULES}
    state: dict[str, int] = {}  # 1: on the current path, 2: done

    def visit(module: str, trail: list[str]) -> None:
        state[module] = 1
        for target in sorted(graph[module] - {module}):
            if state.get(target) == 1:
                cycle = [*trail[trail.index(target):], target]
                pytest.fail("import cycle: " + " -> ".join(m or "rlmpc" for m in cycle))
            if not state.get(target):
                visit(target, [*trail, target])
        state[module] = 2

    for module in sorted(graph):
        if not state.get(module):
            visit(module, [module])


def _import_graph(root: Path = PACKAGE) -> dict[str, frozenset[str]]:
    """Module -> the rlmpc modules it imports anywhere: at import time, inside functions and
    under ``if TYPE_CHECKING:`` (a type-only import is a dependency all the same)."""
    return {_dotted(path, root): frozenset(m for _, m in _imports(path, root=root))
            - {_dotted(path, root)} for path in sorted(root.rglob("*.py"))}


def _components(graph: dict[str, frozenset[str]]) -> list[frozenset[str]]:
    """The strongly connected components of more than one module (Tarjan's algorithm,
    iterative): the sets of modules each of which imports every other, through the rest."""
    index: dict[str, int] = {}
    lowest: dict[str, int] = {}
    stack: list[str] = []
    components: list[frozenset[str]] = []
    for start in sorted(graph):
        if start in index:
            continue
        index[start] = lowest[start] = len(index)
        stack.append(start)
        work = [(start, iter(sorted(graph[start])))]
        while work:
            module, targets = work[-1]
            target = next(targets, None)
            if target is None:  # module done: it roots a component or hands its lowest up
                work.pop()
                if work:
                    lowest[work[-1][0]] = min(lowest[work[-1][0]], lowest[module])
                if lowest[module] == index[module]:
                    members = stack[stack.index(module):]
                    del stack[stack.index(module):]
                    if len(members) > 1:
                        components.append(frozenset(members))
            elif target not in index:
                index[target] = lowest[target] = len(index)
                stack.append(target)
                work.append((target, iter(sorted(graph.get(target, ())))))
            elif target in stack:
                lowest[module] = min(lowest[module], index[target])
    return components


def _shortest_circle(component: frozenset[str], graph: dict[str, frozenset[str]]) -> list[str]:
    """A shortest circle [a, ..., a] from the component's first module a (breadth first,
    inside the component; one exists, as the component is strongly connected)."""
    start = min(component)
    came: dict[str, str] = {}  # module -> the module it was first reached from
    frontier = [start]
    while start not in came:
        reached = []
        for module in frontier:
            for target in sorted(graph[module] & component):
                if target not in came:
                    came[target] = module
                    reached.append(target)
        frontier = reached
    walk = [start]
    while len(walk) == 1 or walk[-1] != start:
        walk.append(came[walk[-1]])
    return walk[::-1]


def _circles(graph: dict[str, frozenset[str]]) -> dict[frozenset[str], str]:
    """Each component of more than one module, read as a circle through its first module
    (and the modules of the component off that circle)."""
    found: dict[frozenset[str], str] = {}
    for component in _components(graph):
        circle = _shortest_circle(component, graph)
        rest = sorted(component - set(circle))
        found[component] = " -> ".join(m or "rlmpc" for m in circle) + (
            f" (and {', '.join(rest)})" if rest else "")
    return found


def test_no_import_circles_anywhere() -> None:
    """No two modules import each other, directly or around a circle, at import time or
    not: a circle means neither can be read, tested or moved without the other."""
    circles = _circles(_import_graph())
    new = sorted(text for members, text in circles.items() if members not in CIRCLES_TODAY)
    assert not new, ("import circles: " + "; ".join(new) + "; move what they share into a "
                     "module below them, or let only the higher one import the lower")
    gone = sorted(", ".join(sorted(members)) for members in set(CIRCLES_TODAY) - set(circles))
    assert not gone, f"no longer a circle: {'; '.join(gone)}; remove from CIRCLES_TODAY"


@pytest.mark.parametrize("files, expected", [
    ({"a.py": "if TYPE_CHECKING:\n    from .b import B\n",
      "b.py": "def f():\n    from . import a\n"}, ["p.a -> p.b -> p.a"]),
    ({"a.py": "from .b import f\n", "b.py": "from .c import g\n",
      "c.py": "import rlmpc.p.a\n", "d.py": "from .a import x\n"},
     ["p.a -> p.b -> p.c -> p.a"]),
    ({"a.py": "from .b import f\n", "b.py": "from .c import g\n", "c.py": ""}, []),
    ({"a.py": "from . import b, c\n", "b.py": "from .a import x\n",
      "c.py": "from .a import y\n"}, ["p.a -> p.b -> p.a (and p.c)"]),
    ({"a.py": "from .b import f\n", "b.py": "from .a import g\n",
      "c.py": "from .d import f\n", "d.py": "def f():\n    import rlmpc.p.c\n"},
     ["p.a -> p.b -> p.a", "p.c -> p.d -> p.c"]),
])
def test_import_circles_are_found_inside_a_package(tmp_path: Path, files: dict[str, str],
                                                   expected: list[str]) -> None:
    """The circle check on a package rlmpc/p: type-only and function-level imports count."""
    package = tmp_path / "rlmpc"
    (package / "p").mkdir(parents=True)
    (package / "__init__.py").write_text("")
    (package / "p" / "__init__.py").write_text("")
    for name, source in files.items():
        (package / "p" / name).write_text(source)
    assert sorted(_circles(_import_graph(package)).values()) == expected


@pytest.mark.parametrize("source, expected", [
    ("from ..sets.zonotope import Zonotope\n", "sets.zonotope"),
    ("from .. import limits as _limits\n", "limits"),
    ("from .robot import DifferentialDriveRobot\n", "model.robot"),
    ("from . import robot\n", "model.robot"),
    ("from rlmpc.control.qp import QPStatus\n", "control.qp"),
    ("import rlmpc.studies.scenario\n", "studies.scenario"),
    ("def f():\n    from ...rlmpc import x\n", None),
])
def test_imports_are_resolved_as_python_does(tmp_path: Path, source: str,
                                             expected: str | None) -> None:
    """The resolution the layer check relies on, on a module at rlmpc/model/probe.py."""
    package = tmp_path / "rlmpc"
    (package / "model").mkdir(parents=True)
    for name in ("__init__.py", "limits.py", "model/__init__.py", "model/robot.py"):
        (package / name).write_text("")
    for name in ("sets/zonotope.py", "control/qp.py", "studies/scenario.py"):
        (package / name).parent.mkdir(exist_ok=True)
        (package / name).write_text("")
    probe = package / "model" / "probe.py"
    probe.write_text(source)
    if expected is None:
        with pytest.raises(AssertionError, match="above rlmpc"):
            _imports(probe, root=package)
    else:
        assert [m for _, m in _imports(probe, root=package)] == [expected]
