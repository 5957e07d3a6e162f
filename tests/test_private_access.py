"""No module reads another object's private attribute.

Every module under src/rlmpc is parsed with ``ast``; an attribute access ``x._name`` (one
leading underscore, not a dunder) is allowed only where ``x`` is ``self`` or ``cls``, or
the name of a class defined in the same module (the module's own private helper, e.g.
``Interval._of`` in sets/interval.py).
Everything else is a read of another class's internals: the owner should expose what is
needed (``qp.design()``, ``follower.emergency_box``, ``controller.planner``, ...).
"""

from __future__ import annotations

import ast
from pathlib import Path

SOURCE = Path(__file__).resolve().parent.parent / "src" / "rlmpc"

# (module, expression) pairs allowed, with the reason.
ALLOWED: dict[tuple[str, str], str] = {
    ("studies/executors.py", "os._exit"):
        "the standard library's documented immediate exit of a forked child",
    ("cli.py", "argparse._SubParsersAction"):
        "the standard library's type of add_subparsers(), named for a type annotation",
    ("bench/embedded/tinympc_job.py", "solver._solver"):
        "TinyMPC's Python API reaches its solution and code generator only through _solver",
}

# Reads still to be replaced by the owner's public accessor (each must still occur, so the
# list only shrinks): the studies and speed-profile modules are being reworked.
PENDING: dict[tuple[str, str], str] = {
    ("studies/certified.py", "controller._samples"): "controller.trajectory_samples",
    ("studies/certified.py", "controller._planner"): "controller.planner",
    ("model/profile.py", "limits._gains"): "a public method of SpeedLimits",
    ("model/profile.py", "limits._band"): "a public method of SpeedLimits",
    ("model/profile.py", "limits._profile_acceleration"): "a public method of SpeedLimits",
    ("model/profile.py", "limits._smallest_radius"): "a public method of SpeedLimits",
}


class _Reads(ast.NodeVisitor):
    """Collects ``x._name`` reads whose ``x`` is not self, cls or the enclosing class."""

    def __init__(self, tree: ast.Module) -> None:
        self.classes = {node.name for node in ast.walk(tree) if isinstance(node, ast.ClassDef)}
        self.found: list[tuple[int, str]] = []

    def visit_Attribute(self, node: ast.Attribute) -> None:
        name = node.attr
        if name.startswith("_") and not (name.startswith("__") and name.endswith("__")):
            owner = node.value
            if not (isinstance(owner, ast.Name)
                    and (owner.id in ("self", "cls") or owner.id in self.classes)):
                self.found.append((node.lineno, ast.unparse(node)))
        self.generic_visit(node)


def _private_reads() -> dict[tuple[str, str], list[int]]:
    reads: dict[tuple[str, str], list[int]] = {}
    for path in sorted(SOURCE.rglob("*.py")):
        tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
        visitor = _Reads(tree)
        visitor.visit(tree)
        module = path.relative_to(SOURCE).as_posix()
        for line, text in visitor.found:
            # a chain a.b._c is keyed by its last two parts (the owner and the attribute)
            key = (module, ".".join(text.split(".")[-2:]))
            reads.setdefault(key, []).append(line)
    return reads


def test_no_module_reads_another_objects_private_attribute() -> None:
    reads = _private_reads()
    offending = {key: lines for key, lines in reads.items()
                 if key not in ALLOWED and key not in PENDING}
    assert not offending, "\n".join(
        f"{module}:{lines[0]}: {text} reads a private attribute of another object; give its "
        "class a public accessor" for (module, text), lines in sorted(offending.items()))


def test_the_pending_list_only_shrinks() -> None:
    reads = _private_reads()
    stale = [key for key in list(PENDING) + list(ALLOWED) if key not in reads]
    assert not stale, f"no longer read, remove from the lists: {stale}"


def test_the_scan_finds_a_private_read() -> None:
    tree = ast.parse("class A:\n    def f(self, qp):\n        return qp._slack, self._own, "
                     "A._helper, B._other\n")
    visitor = _Reads(tree)
    visitor.visit(tree)
    assert visitor.found == [(3, "qp._slack"), (3, "B._other")]
