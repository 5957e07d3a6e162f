"""One-line refusals of a scenario file's data: the schema's errors, translated.

pydantic reports every error of a document in its own words; a scenario file gets one line,
for the first error in the file's order, naming the file, the key path as the file writes it,
the value as written (JSON-like, abbreviated), what is wrong and what is allowed::

    s.toml: laguerre.pole = 1.5 is out of range; allowed: a number in [0, 1)
    s.toml: plant.slip_events[2].end = 3.0 is not after start = 5; allowed: ...

"allowed" is rendered from the key's fragment of the published JSON Schema
(:func:`~rlmpc.studies.schema.scenario_json_schema`), so a message and the schema an editor
checks with cannot disagree. A refusal by a rule the schema cannot express
(:data:`~rlmpc.studies.schema.LOADER_ONLY_RULES`) is a :class:`ScenarioRuleError` naming it.

Invariant: the work is bounded by the data's size, whatever it holds: a value is echoed by
:func:`~rlmpc._checks.show` (which stops after the characters it prints, so a YAML alias bomb
costs O(1)), a list by its length, and the errors are ordered without listing a table's keys
more than once.
"""

from __future__ import annotations

import json
import re
from collections.abc import Callable
from typing import Any

from pydantic import ValidationError

from .. import limits
from .._checks import show
from ..errors import ScenarioError
from .schema import LOADER_ONLY_RULES, TABLES, ScenarioFile, _schema

__all__ = ["ScenarioRuleError", "kind_of", "show_value", "validate_data"]

_MISSING = object()
# Tables whose keys are scenario keys (an unknown one is "unknown key a.b"); the others
# (tube.region, plant.slip_events[i]) are one value each ("a.b = {..} has the unknown key c").
_KEY_TABLES = ("campaign.grid",)
_RANGE = {"greater_than", "greater_than_equal", "less_than", "less_than_equal",
          "finite_number"}
_TEXT = {"string_too_short", "string_too_long", "string_pattern_mismatch"}


class ScenarioRuleError(ScenarioError):
    """A scenario refused by one of :data:`~rlmpc.studies.schema.LOADER_ONLY_RULES`, the
    rules a JSON Schema validator does not check; ``rule`` is its name."""

    def __init__(self, message: str, rule: str = "") -> None:
        super().__init__(message)
        self.rule = rule

    def __reduce__(self) -> tuple[type[ScenarioRuleError], tuple[str, str]]:
        return type(self), (str(self), self.rule)  # pickled whole, e.g. out of a worker


def show_value(value: Any) -> str:
    """``value`` as it is written in a file (JSON-like), abbreviated: work bounded, one line."""
    return show(value, style="json")


def kind_of(value: Any) -> str:
    return {bool: "boolean", int: "integer", float: "number", str: "string", list: "list",
            dict: "table"}.get(type(value), type(value).__name__)


def _key(key: Any) -> str:
    """A key of the file as text for a dotted name: itself if short text, else abbreviated."""
    if isinstance(key, str) and len(key) <= limits.SHOWN_CHARACTERS and key.isprintable():
        return key
    return show(key, style="json")


def validate_data(data: Any, source: str) -> ScenarioFile:
    """``data`` (a file's plain data) validated by the schema's models.

    Raises:
        ScenarioError: one line for the first error in the file's order
            (:class:`ScenarioRuleError` if a loader-only rule refused it).
    """
    if not isinstance(data, dict):
        raise ScenarioError(f"{source}: the file must hold tables (a mapping), got "
                            f"{kind_of(data)} {show_value(data)}; allowed: {', '.join(TABLES)}")
    try:
        return ScenarioFile.model_validate(data)
    except ValidationError as e:
        errors = e.errors(include_url=False, include_input=False)
        places: dict[int, dict[Any, int]] = {}
        first = min(errors, key=lambda error: _place(data, error["loc"], places))
        message, rule = _message(first, data, source)
        if rule:
            raise ScenarioRuleError(f"{source}: {message}", rule) from None
        raise ScenarioError(f"{source}: {message}") from None


def _place(data: Any, loc: tuple[Any, ...], places: dict[int, dict[Any, int]]) -> tuple[int, ...]:
    """Where ``loc`` is in the file: the index of each key in its table (a key it lacks:
    after them all) and of each entry in its list. Keys are listed once per table."""
    order = []
    node = data
    for part in loc:
        if isinstance(node, dict):
            index = places.get(id(node))
            if index is None:
                index = places[id(node)] = {key: i for i, key in enumerate(node)}
            order.append(index.get(part, len(index)))
            node = node.get(part)
        elif isinstance(node, list) and isinstance(part, int):
            order.append(part)
            node = node[part] if 0 <= part < len(node) else None
        # else: a union's tag (weights: "diagonal" or "matrix") has no place of its own
    return tuple(order)


def _resolve(fragment: Any) -> dict[str, Any]:
    if not isinstance(fragment, dict):
        return {}
    if "$ref" in fragment:
        return _schema()["$defs"][fragment["$ref"].rsplit("/", 1)[-1]]  # type: ignore[no-any-return]
    return fragment


def _walk(data: Any, loc: tuple[Any, ...]) -> tuple[str, Any, dict[str, Any], list[Any]]:
    """Along ``loc``: the dotted key path, the value there (or _MISSING), its schema fragment
    and the (path, value, fragment, fragment of its key) of every table or list above it
    (a weight's branch, diagonal or matrix, and the weight's own fragment)."""
    name, node, fragment, named = "", data, _schema(), _schema()
    trail: list[tuple[str, Any, dict[str, Any], dict[str, Any]]] = []
    for part in loc:
        if isinstance(node, list) and isinstance(part, str):  # a union's tag: its branch
            fragment = next((branch for branch in _resolve(fragment).get("oneOf", [])
                             if branch.get("title") == part), {})
            continue
        trail.append((name, node, _resolve(fragment), _resolve(named)))
        resolved = _resolve(fragment)
        if isinstance(node, list) and isinstance(part, int):
            name = f"{name}[{part}]"
            node = node[part] if 0 <= part < len(node) else _MISSING
            fragment = resolved.get("items", {})
        else:
            name = f"{name}.{_key(part)}" if name else _key(part)
            node = node.get(part, _MISSING) if isinstance(node, dict) else _MISSING
            fragment = resolved.get("properties", {}).get(part, {})
        named = fragment
    trail.append((name, node, _resolve(fragment), _resolve(named)))
    return name, node, _resolve(fragment), trail


def _message(error: dict[str, Any], data: Any, source: str) -> tuple[str, str]:
    """The refusal (after the file's name) and the loader-only rule behind it, or "".

    In the file's words: an integer past float64 is out of range, a quoted number has the
    wrong type and a hint how to write it."""
    kind, loc = error["type"], error["loc"]
    name, value, fragment, trail = _walk(data, loc)
    shown = show_value(value)
    if kind in ("extra_forbidden", "invalid_key"):
        parent, table, above, _ = trail[-2]
        if "." not in parent or parent in _KEY_TABLES:
            keys = ", ".join(_resolve(above).get("properties", {}))
            return f"unknown key {name} = {shown}; allowed: {keys}", ""
        return (f"{parent} = {show_value(table)} has the unknown key {_key(loc[-1])}; allowed: "
                f"{allowed(above)}"), ""
    if kind == "missing":
        parent, table, above, _ = trail[-2]
        return (f"{parent} = {show_value(table)} has no key {_key(loc[-1])}; allowed: "
                f"{allowed(above)}"), ""
    if kind in LOADER_ONLY_RULES:
        context = error.get("ctx", {})
        text = context.get("allowed") or allowed(fragment)
        echo = "" if kind == "grid_points" else f" = {shown}"
        return f"{name}{echo} {context.get('problem', '')}; allowed: {text}", kind
    # A list's length is its first check (pydantic checks a short one after its entries).
    for at, entries, where, named in trail:
        least, most = where.get("minItems"), where.get("maxItems")
        if isinstance(entries, list) and (least is not None and len(entries) < least
                                          or most is not None and len(entries) > most):
            return _length(at, entries, least, most, allowed(named)), ""
    key_table = "." not in name or name in _KEY_TABLES
    text = allowed(trail[-1][3], key_table=key_table)
    if kind in _TEXT:
        return f"{name} = {shown} is empty, too long or not printable; allowed: {text}", ""
    if kind == "literal_error" and isinstance(value, str):
        return f"{name} = {shown} is not a known choice; allowed: {text}", ""
    if kind in _RANGE or kind == "float_type" and _is_integer(value):
        cost = _COSTS.get(re.sub(r"\[\d+\]", "", name))
        high = fragment.get("maximum")
        why = f" ({cost(value)})" if cost and _is_integer(value) and high is not None and \
            value > high else ""
        rule = "finite" if kind == "finite_number" else "float64" if kind == "float_type" else ""
        return f"{name} = {shown} is out of range{why}; allowed: {text}", rule
    rule = "integer" if kind == "int_type" and isinstance(value, float) and \
        value.is_integer() else ""
    hint = _hint(value, text, source) if isinstance(value, str) else ""
    return f"{name} = {shown} has the wrong type ({kind_of(value)}); allowed: {text}{hint}", rule


def _length(name: str, value: list[Any], least: int | None, most: int | None,
            text: str) -> str:
    if least != most and most is not None and len(value) > most:
        return (f"{name} = {show_value(value)} has {len(value):,} elements, more than {most:,} "
                f"(rlmpc.limits); allowed: {text}")
    return f"{name} = {show_value(value)} has {len(value)} elements; allowed: {text}"


def _is_integer(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _hint(text: str, allowed_text: str, source: str) -> str:
    """For a number written as text: how to write it."""
    if not allowed_text.startswith(("a number", "a list")):
        return ""
    try:
        float(text)
    except ValueError:
        return ""
    if source.endswith((".yaml", ".yml")):
        return " (YAML 1.1 reads 1e-5 as text: write 1.0e-5)"
    return " (write the number without quotes)"


# --- "allowed", from the JSON Schema ---------------------------------------------------------


def allowed(fragment: dict[str, Any], key_table: bool = False) -> str:
    """What a key of this JSON Schema fragment allows, in words (e.g. "a number in [0, 1)").

    A table of scenario keys (``key_table``) lists its keys; a table that is one value lists
    each key with what it allows."""
    node = _resolve(fragment)
    unit = node.get("x-unit", "")
    if "oneOf" in node:
        return " or ".join(allowed(branch) for branch in node["oneOf"])
    if "enum" in node:
        return "one of " + ", ".join(json.dumps(option) for option in node["enum"])
    kind = node.get("type")
    if kind == "boolean":
        return "true or false"
    if kind == "string":
        return f"a string of at most {node.get('maxLength', 0)} printable characters"
    if kind in ("number", "integer"):
        return _range(node, unit)
    if kind == "array":
        items = _plural(allowed(node.get("items", {})))
        least, most = node.get("minItems"), node.get("maxItems")
        count = (f"a list of {least}" if least == most and least is not None else
                 f"a list of at most {most:,}" if most is not None else "a list of")
        what = "" if not unit else f" {unit}" if unit.startswith("[") else f" ({unit})"
        return f"{count} {items}{what}"
    if kind == "object":
        keys = node.get("properties", {})
        if key_table:
            return "a table of " + ", ".join(keys)
        parts = [f"{key} ({allowed(value)})" for key, value in keys.items()]
        listed = ", ".join(parts[:-1]) + " and " + parts[-1] if len(parts) > 1 else parts[0]
        return "a table with " + listed
    return "a value of the schema"


def _range(node: dict[str, Any], unit: str) -> str:
    low_open, high_open = "exclusiveMinimum" in node, "exclusiveMaximum" in node
    low = node.get("exclusiveMinimum", node.get("minimum"))
    high = node.get("exclusiveMaximum", node.get("maximum"))
    if node["type"] == "integer":
        return f"an integer >= {low}" + (f", at most {high:,}" if high is not None else "")
    where = f" ({unit})" if unit else ""
    if low is not None and high is not None and not (low_open or high_open) and low == -high:
        return f"a number{where}, at most {high:g} in magnitude"
    if low is not None and high is not None and (high_open or high < 1e4):
        # a natural range as an interval; a magnitude bound of rlmpc.limits as "at most"
        return (f"a number in {'(' if low_open else '['}{low:g}, {high:g}"
                f"{')' if high_open else ']'}{where}")
    text = "a number" + (f" {'>' if low_open else '>='} {low:g}" if low is not None else "")
    return text + where + (f", at most {high:g}" if high is not None else "")


def _plural(text: str) -> str:
    """"a number > 0" -> "numbers > 0": the items of a list."""
    return re.sub(r"^an? (number|integer|list|table|string)\b", r"\1s", text)


# --- what a value past its limit would take --------------------------------------------------


def _steps_cost(steps: int) -> str:
    return (f"a run would record about {limits.format_bytes(limits.run_bytes(steps))}, more "
            f"than {limits.format_bytes(limits.MAX_RUN_BYTES)} (rlmpc.limits.MAX_RUN_BYTES)")


def _horizon_cost(horizon: int) -> str:
    need = limits.basis_bytes([horizon, horizon], horizon)
    return (f"standard MPC would have 2 x {show(horizon)} decision variables and matrices of "
            f"about {limits.format_bytes(need)}")


def _order_cost(order: int) -> str:
    return f"its Laguerre network alone would take {limits.format_bytes(8 * order * order)}"


_COSTS: dict[str, Callable[[int], str]] = {
    "run.steps": _steps_cost, "laguerre.horizon": _horizon_cost,
    "campaign.grid.horizon": _horizon_cost, "laguerre.orders": _order_cost,
}
