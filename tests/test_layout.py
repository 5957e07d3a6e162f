"""The package's shape: modules of a readable size, and imports that point only downward.

Both read the source with ``ast`` (nothing is imported), so they hold for any working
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
    ("cli", "__main__", "__init__"),
)
LEVEL = {name: level for level, names in enumerate(LAYERS) for name in names}

# The imports that point up a layer today, as (importing file, imported module). The list
# may only shrink, as TOO_LONG_TODAY.
UPWARD_TODAY = frozenset({
    ("model/plant.py", "sets.zonotope"),  # a linear plant draws its disturbances in D
    ("model/problem.py", "sets.zonotope"),  # the problem holds D, E and U as zonotopes
})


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
