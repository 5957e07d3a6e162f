"""Generated scenario files, drawn from the published JSON Schema: valid ones (every key in
its range), ones near the paper's values (most of which load), and one-key mutations of
those into invalid ones (just past a bound, the wrong type, the wrong length, an unknown key).

Shared by the tests of the schema (tests/test_schema*.py)."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import yaml
from hypothesis import strategies as st

from rlmpc.studies.scenario import Scenario
from rlmpc.studies.schema import scenario_json_schema

SCHEMA = scenario_json_schema()
PAPER = Scenario().as_dict()


def resolve(fragment: dict[str, Any]) -> dict[str, Any]:
    if "$ref" in fragment:
        return SCHEMA["$defs"][fragment["$ref"].rsplit("/", 1)[-1]]
    return fragment


def _bounds(node: dict[str, Any]) -> tuple[Any, bool, Any, bool]:
    low = node.get("exclusiveMinimum", node.get("minimum"))
    high = node.get("exclusiveMaximum", node.get("maximum"))
    return low, "exclusiveMinimum" in node, high, "exclusiveMaximum" in node


def valid(fragment: dict[str, Any]) -> st.SearchStrategy[Any]:
    """Values the fragment accepts (a weight matrix is not always symmetric, a slip event
    not always after its start: the loader's cross-field rules may still refuse them)."""
    node = resolve(fragment)
    if "oneOf" in node:
        return st.one_of([valid(branch) for branch in node["oneOf"]])
    if "enum" in node:
        return st.sampled_from(node["enum"])
    kind = node.get("type")
    if kind == "boolean":
        return st.booleans()
    if kind == "string":
        return st.sampled_from(["p.csv", "missing.csv", "sub/p.csv"])
    if kind == "integer":
        low, _, high, _ = _bounds(node)
        small = st.integers(low, min(high, low + 40))
        return st.one_of(small, small, st.sampled_from([low, high]))
    if kind == "number":
        low, low_open, high, high_open = _bounds(node)
        edges = [v for v, is_open in ((low, low_open), (high, high_open))
                 if v is not None and not is_open]
        inner = st.floats(low, high, exclude_min=low_open, exclude_max=high_open,
                          allow_nan=False, allow_infinity=False)
        near = st.floats(low if low is not None else -10.0,
                         min(high, 10.0 * max(abs(low or 0.0), 1.0)) if high is not None
                         else 10.0 * max(abs(low or 0.0), 1.0),
                         exclude_min=low_open, exclude_max=high_open, allow_nan=False)
        return st.one_of(near, near, inner, *([st.sampled_from(edges)] if edges else []))
    if kind == "array":
        least = node.get("minItems", 0)
        most = node.get("maxItems")
        most = least + 3 if most is None else min(most, least + 3)
        return st.lists(valid(node.get("items", {})), min_size=least, max_size=most)
    if kind == "object":
        return st.fixed_dictionaries({}, optional={
            key: valid(value) for key, value in node.get("properties", {}).items()})
    return st.none()


def _grid_lists(fragment: dict[str, Any]) -> dict[str, Any]:
    return {key: st.lists(valid(resolve(value)["items"]), min_size=1, max_size=3)
            for key, value in resolve(fragment)["properties"].items()}


@st.composite
def valid_data(draw: st.DrawFn) -> dict[str, Any]:
    """A file of a few tables, each of a few keys, every value in its range."""
    tables = SCHEMA["properties"]
    data: dict[str, Any] = {}
    for table in draw(st.lists(st.sampled_from(sorted(tables)), max_size=4, unique=True)):
        node = resolve(tables[table])
        keys = draw(st.lists(st.sampled_from(sorted(node["properties"])), min_size=1,
                             max_size=3, unique=True))
        content = {}
        for key in keys:
            if (table, key) == ("campaign", "grid"):
                lists = _grid_lists(node["properties"]["grid"])
                names = draw(st.lists(st.sampled_from(sorted(lists)), min_size=1, max_size=2,
                                      unique=True))
                content[key] = {name: draw(lists[name]) for name in names}
            else:
                content[key] = draw(valid(node["properties"][key]))
        data[table] = content
    return data


def _scaled(value: Any, factor: float) -> Any:
    if isinstance(value, (bool, str)):
        return value
    if isinstance(value, int):
        return max(1, round(value * factor))
    if isinstance(value, float):
        return value * factor
    if isinstance(value, list):
        return [_scaled(entry, factor) for entry in value]
    if isinstance(value, dict):
        return {key: _scaled(entry, factor) for key, entry in value.items()}
    return value


@st.composite
def near_paper_data(draw: st.DrawFn) -> dict[str, Any]:
    """The paper's scenario with a few keys scaled by 0.5 to 1.5 (or flipped): most load."""
    keys = sorted((table, key) for table, content in PAPER.items() for key in content
                  if key != "slip_events")
    data: dict[str, Any] = {}
    for table, key in draw(st.lists(st.sampled_from(keys), min_size=1, max_size=4,
                                    unique=True)):
        value = PAPER[table][key]
        node = resolve(resolve(SCHEMA["properties"][table])["properties"][key])
        if "enum" in node:
            changed = draw(st.sampled_from(node["enum"]))
        elif isinstance(value, bool):
            changed = draw(st.booleans())
        else:
            changed = _scaled(value, draw(st.floats(0.5, 1.5)))
        data.setdefault(table, {})[key] = changed
    return data


def _past(node: dict[str, Any]) -> list[Any]:
    """Values just outside what ``node`` accepts."""
    kind = node.get("type")
    if "oneOf" in node:
        return [[1.0], "diagonal", [[1.0, 2.0], [3.0]]]
    if "enum" in node:
        return ["nothing", 1, None, node["enum"][0].upper() + "!"]
    if kind == "boolean":
        return [1, "true", None]
    if kind == "string":
        return ["", "a\tb", "a\u2028b", 3, "x" * 4097]
    low, low_open, high, high_open = _bounds(node)
    if kind in ("number", "integer"):
        out: list[Any] = [float("nan"), float("inf"), True, str(low), [low]]
        if low is not None:
            out += [low if low_open else (low - 1 if kind == "integer"
                                          else math.nextafter(low, -math.inf))]
        if high is not None:
            out += [high if high_open else (high + 1 if kind == "integer"
                                            else math.nextafter(high, math.inf))]
        if kind == "integer":
            out += [float(low) if low is not None else 1.0, 10**400]
        else:
            out += [10**400]
        return out
    if kind == "array":
        least, most = node.get("minItems", 0), node.get("maxItems")
        sample = [1.0] if resolve(node.get("items", {})).get("type") != "array" else [[1.0, 1.0]]
        out = [[], sample * (least - 1) if least else "x", {"a": 1}, 1.5]
        if most is not None and most < 5000:
            out.append(sample * (most + 1))
        return out
    if kind == "object":
        return [3, [1, 2], {"no_such_key": 1}]
    return [None]


@st.composite
def mutated_data(draw: st.DrawFn) -> dict[str, Any]:
    """A near-paper or valid file with one key (or table) made invalid."""
    data = draw(st.one_of(near_paper_data(), valid_data()))
    tables = SCHEMA["properties"]
    table = draw(st.sampled_from(sorted(tables)))
    node = resolve(tables[table])
    how = draw(st.integers(0, 9))
    if how == 0:
        data[draw(st.sampled_from(["robots", "grid", "Robot", "x"]))] = {"a": 1}
    elif how == 1:
        data[table] = draw(st.sampled_from([3, [1], "table", True]))
    elif how == 2:
        data.setdefault(table, {})[draw(st.sampled_from(["wheel_radios", "kinds", "1",
                                                         "Steps"]))] = 1.0
    else:
        key = draw(st.sampled_from(sorted(node["properties"])))
        fragment = resolve(node["properties"][key])
        if key == "grid":
            name = draw(st.sampled_from(sorted(resolve(fragment)["properties"])))
            axis = resolve(resolve(fragment)["properties"][name])
            bad = draw(st.sampled_from(_past(resolve(axis["items"])) + [[], "x"]))
            data.setdefault(table, {})[key] = {name: [bad] if not isinstance(bad, list) or
                                               bad == [] else bad}
        elif fragment.get("type") == "array" and "items" in fragment and draw(st.booleans()):
            good = draw(valid(fragment))
            if good:
                index = draw(st.integers(0, len(good) - 1))
                good[index] = draw(st.sampled_from(_past(resolve(fragment["items"]))))
            data.setdefault(table, {})[key] = good
        else:
            data.setdefault(table, {})[key] = draw(st.sampled_from(_past(fragment)))
    return data


def _toml_string(text: str) -> str:
    """A TOML basic string, written apart from the library's writer: JSON's escapes with every
    non-ASCII character as itself (JSON writes U+10000 and above as a surrogate pair, which
    TOML refuses) and DEL escaped (JSON leaves it raw, TOML does not take it raw)."""
    return json.dumps(text, ensure_ascii=False).replace("\x7f", "\\u007f")


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, list):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{_toml_string(str(k))} = {_toml_value(v)}"
                               for k, v in value.items()) + "}"
    return _toml_string("" if value is None else str(value))


def to_toml_text(data: dict[str, Any]) -> str | None:
    """``data`` as TOML (None if TOML cannot hold it: a null, a string past its escapes)."""
    lines = []
    for section, table in data.items():
        if isinstance(table, dict):
            lines.append(f"[{_toml_string(section)}]")
            lines += [f"{_toml_string(str(k))} = {_toml_value(v)}" for k, v in table.items()]
        else:
            lines.insert(0, f"{_toml_string(section)} = {_toml_value(table)}")
    if _holds_none(data):
        return None
    return "\n".join(lines) + "\n"


def _holds_none(value: Any) -> bool:
    if value is None:
        return True
    if isinstance(value, dict):
        return any(_holds_none(v) for v in value.values())
    if isinstance(value, list):
        return any(_holds_none(v) for v in value)
    return False


def write(folder: Path, data: dict[str, Any], suffix: str) -> Path:
    """``data`` as a scenario file in ``folder`` (TOML, or YAML where TOML cannot say it);
    a path file p.csv beside it for reference.path."""
    (folder / "p.csv").write_text("x,y\n0,0\n2,0.5\n4,0\n6,1\n")
    text = to_toml_text(data) if suffix == ".toml" else None
    if text is None:
        suffix = ".yaml"
        text = yaml.safe_dump(data, sort_keys=False)
    path = folder / f"s{suffix}"
    path.write_text(text, encoding="utf-8")
    return path
