"""The field table of the designed controller: one declaration per C struct field.

Each field of the frozen dataclasses of :mod:`rlmpc.control.design` is declared with one of
:func:`integer`, :func:`real`, :func:`array`, :func:`pointer` or :func:`embedded`, which
record its C kind, its length (an expression over the struct's own fields, with ``n`` = 3
states, ``m`` = 2 inputs and ``reference_width`` = 4 numbers per reference sample; dotted
names reach into a child struct) and the condition under which it is present. That table is the layout, written once:

* :func:`check_fields` checks a value against it (``__post_init__``): every integer a
  non-negative ``int``, every real a finite ``float``, every array a read-only C-contiguous
  float64 vector of exactly its length where its condition holds and ``None`` elsewhere;
* :mod:`rlmpc.control.design_header` writes it as the X-macros of
  ``src/rlmpc/_native/controller/rlmpc_fields.h``, which declare the struct fields of
  ``rlmpc.h`` and drive the native binding's parser (``stepmodule.c``);
* :mod:`rlmpc.export.codegen` walks it to write the designated initialisers of an export.

Lengths and conditions are Python expressions of a small subset (names, ``a.b``, integer
literals, ``+ - *``, ``and or not``, ``is None``, ``is not None``) that
:func:`c_expression` translates to C over a struct pointer ``d``.
"""

from __future__ import annotations

import ast
import dataclasses
import functools
from dataclasses import Field as DataclassField
from types import CodeType
from typing import Any, Literal

import numpy as np

from ..errors import ParameterError, ShapeError

__all__ = ["CONSTANTS", "Kind", "LayoutField", "array", "c_expression", "check_fields",
           "embedded", "evaluate", "integer", "layout", "pointer", "real"]

Kind = Literal["int", "real", "array", "pointer", "embedded"]

# The names a length may use besides the struct's fields, with their C spellings.
CONSTANTS: dict[str, tuple[int, str]] = {"n": (3, "RLMPC_STATES"), "m": (2, "RLMPC_INPUTS"),
                                         "reference_width": (4, "RLMPC_REFERENCE_WIDTH")}


@dataclasses.dataclass(frozen=True)
class LayoutField:
    """One struct field: its name (the same in Python and C), kind, length (arrays), the
    condition of its presence (arrays, pointers: ``""`` always, ``"?"`` either), its child
    struct's class name (pointers, embedded structs) and its meaning (the C comment)."""

    name: str
    kind: Kind
    meaning: str
    length: str = ""
    when: str = ""
    child: str = ""


def _declare(kind: Kind, meaning: str, length: str = "", when: str = "",
             child: str = "") -> Any:
    return dataclasses.field(metadata={"layout": (kind, meaning, length, when, child)})


def integer(meaning: str) -> Any:
    """An ``int`` field (a count or a flag, >= 0)."""
    return _declare("int", meaning)


def real(meaning: str) -> Any:
    """A ``c_float`` field."""
    return _declare("real", meaning)


def array(length: str, meaning: str, when: str = "") -> Any:
    """A ``const c_float *`` field of ``length`` entries, present where ``when`` holds."""
    return _declare("array", meaning, length, when)


def pointer(child: str, meaning: str, when: str = "") -> Any:
    """A ``const <child> *`` field; ``when="?"``: it may be NULL (``None``)."""
    return _declare("pointer", meaning, when=when, child=child)


def embedded(child: str, meaning: str, optional: bool = True) -> Any:
    """A ``<child>`` struct held by value; ``None`` in Python is the zero struct in C, allowed
    only where ``optional`` (the C parser refuses a zero struct where it is required)."""
    return _declare("embedded", meaning, when="?" if optional else "", child=child)


@functools.lru_cache(maxsize=64)  # keyed on the class: a handful of design classes
def layout(cls: type) -> tuple[LayoutField, ...]:
    """The table of one design class, in declaration order (the C struct's order)."""
    fields: tuple[DataclassField[Any], ...] = dataclasses.fields(cls)
    return tuple(LayoutField(f.name, *f.metadata["layout"][:2], *f.metadata["layout"][2:])
                 for f in fields)


class _Scope:
    """A struct's fields and the constants, as names for :func:`evaluate`."""

    def __init__(self, value: object) -> None:
        self.value = value

    def __getitem__(self, name: str) -> Any:
        if name in CONSTANTS:
            return CONSTANTS[name][0]
        return getattr(self.value, name)


def evaluate(expression: str, value: object) -> Any:
    """``expression`` (a length or condition of the table) over ``value``'s fields."""
    return _evaluate_in(expression, _Scope(value))


_NO_BUILTINS: dict[str, Any] = {"__builtins__": {}}


def _evaluate_in(expression: str, scope: _Scope) -> Any:
    """:func:`evaluate` in a scope made once for all of a value's expressions."""
    return eval(_compiled(expression), _NO_BUILTINS, scope)  # type: ignore[arg-type]


@functools.lru_cache(maxsize=512)  # keyed on the text: the table's few dozen expressions
def _compiled(expression: str) -> CodeType:
    """``expression`` compiled once (compiling is most of an evaluation's time)."""
    return compile(expression, "<layout>", "eval")


def c_expression(expression: str, kinds: dict[str, dict[str, LayoutField]], struct: str,
                 target: str = "d") -> str:
    """``expression`` in C over ``target``, a pointer to a ``struct`` (a class name of the
    table ``kinds``): a field ``x`` reads ``target->x``, ``a.b`` follows a pointer with
    ``->`` and an embedded struct with ``.``, ``x is None`` is ``x == NULL``; an integer
    field is read as ``RLMPC_COUNT(...)`` (``rlmpc.h``: a wide integer type)."""
    def walk(node: ast.AST) -> tuple[str, str]:  # (C text, the struct class it names or "")
        if isinstance(node, ast.Name):
            if node.id in CONSTANTS:
                return CONSTANTS[node.id][1], ""
            f = kinds[struct][node.id]
            return _counted(f"{target}->{node.id}", f), f.child
        if isinstance(node, ast.Attribute):
            text, child = walk(node.value)
            parent_field = _field_at(node.value, kinds, struct)
            f = kinds[child][node.attr]
            joiner = "->" if parent_field.kind == "pointer" else "."
            return _counted(f"{_uncounted(text)}{joiner}{node.attr}", f), f.child
        if isinstance(node, ast.Constant) and isinstance(node.value, int):
            return str(node.value), ""
        if isinstance(node, ast.BinOp) and type(node.op) in _OPERATORS:
            return (f"({walk(node.left)[0]} {_OPERATORS[type(node.op)]} "
                    f"{walk(node.right)[0]})"), ""
        if isinstance(node, ast.BoolOp):
            joiner = " && " if isinstance(node.op, ast.And) else " || "
            return "(" + joiner.join(walk(v)[0] for v in node.values) + ")", ""
        if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.Not):
            return f"!({walk(node.operand)[0]})", ""
        if (isinstance(node, ast.Compare) and len(node.ops) == 1
                and isinstance(node.ops[0], (ast.Is, ast.IsNot))
                and isinstance(node.comparators[0], ast.Constant)
                and node.comparators[0].value is None):
            sign = "==" if isinstance(node.ops[0], ast.Is) else "!="
            return f"({walk(node.left)[0]} {sign} NULL)", ""
        raise ValueError(f"the layout expression {expression!r} uses {ast.dump(node)}")

    return walk(ast.parse(expression, mode="eval").body)[0]


_OPERATORS: dict[type, str] = {ast.Add: "+", ast.Sub: "-", ast.Mult: "*"}


def _counted(text: str, f: LayoutField) -> str:
    """An integer field read as RLMPC_COUNT(...) (a wide integer: products of counts do not
    overflow int), anything else as it is."""
    return f"RLMPC_COUNT({text})" if f.kind == "int" else text


def _uncounted(text: str) -> str:
    return text[len("RLMPC_COUNT("):-1] if text.startswith("RLMPC_COUNT(") else text


def _field_at(node: ast.AST, kinds: dict[str, dict[str, LayoutField]],
              struct: str) -> LayoutField:
    if isinstance(node, ast.Name):
        return kinds[struct][node.id]
    assert isinstance(node, ast.Attribute)
    return kinds[_field_at(node.value, kinds, struct).child][node.attr]


def check_fields(value: object) -> None:
    """Check (and freeze) the fields of a design dataclass against its table (module
    docstring); arrays are stored as read-only float64 copies. Raises
    :class:`~rlmpc.errors.ParameterError` or :class:`~rlmpc.errors.ShapeError` naming the
    struct, the field, what it must be and what it is."""
    struct = type(value).__name__
    table = layout(type(value))
    scope = _Scope(value)  # reads the fields as they are when an expression is evaluated
    for f in table:
        got = getattr(value, f.name)
        if f.kind == "int":
            if isinstance(got, bool) or not isinstance(got, (int, np.integer)) or got < 0:
                raise ParameterError(f"{struct}.{f.name} ({f.meaning}) must be a whole number "
                                     f">= 0, got {got!r:.60}")
            object.__setattr__(value, f.name, int(got))
        elif f.kind == "real":
            if isinstance(got, bool) or not isinstance(got, (int, float, np.floating)) \
                    or not np.isfinite(got):
                raise ParameterError(f"{struct}.{f.name} ({f.meaning}) must be a finite real "
                                     f"number, got {got!r:.60}")
            object.__setattr__(value, f.name, float(got))
        elif f.kind in ("pointer", "embedded"):
            if got is None:
                if f.when != "?":
                    raise ParameterError(f"{struct}.{f.name} ({f.meaning}) is required, got "
                                         "None")
            elif type(got).__name__ != f.child:
                raise ParameterError(f"{struct}.{f.name} must be a {f.child}, got "
                                     f"{type(got).__name__}")
    for f in table:  # arrays last: their lengths read the counts checked above
        if f.kind != "array":
            continue
        got = getattr(value, f.name)
        if (f.when == "?" and got is None) or (
                f.when not in ("", "?") and not _evaluate_in(f.when, scope)):
            if got is not None:
                raise ParameterError(f"{struct}.{f.name} ({f.meaning}) must be None where "
                                     f"not ({f.when})")
            continue
        length = int(_evaluate_in(f.length, scope))
        if got is None:
            raise ParameterError(f"{struct}.{f.name} ({f.meaning}) is required: {length} "
                                 "float64 entries")
        flat = np.array(got, dtype=np.float64, order="C").reshape(-1)
        if flat.size != length:
            raise ShapeError(f"{struct}.{f.name} ({f.meaning}) must hold {f.length} = "
                             f"{length} entries, got {flat.size}")
        flat.setflags(write=False)
        object.__setattr__(value, f.name, flat)
