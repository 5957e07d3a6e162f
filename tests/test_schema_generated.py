"""Scenario files drawn from the published JSON Schema itself (hypothesis-jsonschema): every
file the schema accepts either loads into a Scenario whose to_toml reads back to an equal
one, or is refused in one line by a rule the schema cannot express
(:data:`~rlmpc.studies.schema.LOADER_ONLY_RULES`); never another exception, and within
bounded time.

What is drawn: any document of the published schema (every table and key optional, every
value in its published range, weights as diagonals or matrices, any reference kind, any
Unicode text), as an editor checks it, written as YAML (safe_dump escapes what YAML cannot
hold literally); the loaded scenario is written back as TOML by to_toml. Two
narrowings keep a load within seconds without hiding a kind of value: a campaign.grid list
holds at most 3 values (each point of a grid of paths designs its own tube while the file
is checked) and a random path at most 20 waypoints (each is profiled and its tube designed).
The schema's own "$id" (a URN) is left out: hypothesis-jsonschema resolves "#/$defs/..."
against it and would fetch it.
"""

from __future__ import annotations

import copy
import os
import time
from pathlib import Path
from typing import Any

import _scenario_corpus as corpus
import jsonschema
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis_jsonschema import from_schema

from rlmpc.errors import ScenarioError
from rlmpc.studies.messages import ScenarioRuleError
from rlmpc.studies.scenario import load_scenario, to_toml
from rlmpc.studies.schema import LOADER_ONLY_RULES, scenario_json_schema

PUBLISHED = scenario_json_schema()
VALIDATOR = jsonschema.Draft202012Validator(PUBLISHED)
GRID_VALUES = 3
PATH_POINTS = 20
LOAD_SECONDS = 30.0  # one load, on a loaded 2-core machine (most take well under a second)
EXAMPLES = int(os.environ.get("RLMPC_GENERATED_EXAMPLES", "150"))


def _drawn_schema() -> dict[str, Any]:
    """The published schema with the narrowings of the module docstring."""
    schema = copy.deepcopy(PUBLISHED)
    schema.pop("$id")
    definitions = schema["$defs"]
    for axis in definitions["GridTable"]["properties"].values():
        axis["maxItems"] = GRID_VALUES
    count = definitions["ReferenceTable"]["properties"]["count"]
    count["maximum"] = PATH_POINTS
    return schema


DRAWN = _drawn_schema()


def test_the_drawn_schema_narrows_only_what_the_docstring_says() -> None:
    """Apart from the $id and the two bounds, what is drawn from is the published schema."""
    drawn, published = copy.deepcopy(DRAWN), copy.deepcopy(PUBLISHED)
    published.pop("$id")
    for schema in (drawn, published):
        for axis in schema["$defs"]["GridTable"]["properties"].values():
            assert axis["type"] == "array"
            axis.pop("maxItems")
        schema["$defs"]["ReferenceTable"]["properties"]["count"].pop("maximum")
    assert drawn == published
    assert all(axis["maxItems"] == GRID_VALUES
               for axis in DRAWN["$defs"]["GridTable"]["properties"].values())
    assert DRAWN["$defs"]["ReferenceTable"]["properties"]["count"]["maximum"] == PATH_POINTS


def _outcome(folder: Path, data: dict[str, Any], suffix: str) -> str:
    """Load the file of ``data``: the Scenario round-trips, or the refusal is one line by a
    loader-only rule; anything else fails the test."""
    assert VALIDATOR.is_valid(data)  # drawn from the schema: the schema accepts it
    path = corpus.write(folder, data, suffix)
    start = time.perf_counter()
    try:
        scenario = load_scenario(path, progress=False)
    except ScenarioRuleError as e:
        outcome = f"refused ({e.rule})"
        message = str(e)
        assert e.rule in LOADER_ONLY_RULES, message
        assert "\n" not in message and message.startswith(f"{path}: "), message
    except ScenarioError as e:  # the schema accepted it: only a loader-only rule may refuse
        pytest.fail(f"refused by no rule beyond the schema: {e}")
    else:
        again = folder / "again.toml"  # to_toml writes TOML, whatever the file's format
        again.write_text(to_toml(scenario), encoding="utf-8")
        assert load_scenario(again, progress=False) == scenario
        outcome = "loaded"
    seconds = time.perf_counter() - start
    assert seconds < LOAD_SECONDS, (seconds, data)
    return outcome


@settings(max_examples=EXAMPLES, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                                 HealthCheck.function_scoped_fixture])
@given(from_schema(DRAWN))
def test_every_file_of_the_schema_loads_or_is_refused_by_a_rule(
        tmp_path_factory: pytest.TempPathFactory, data: dict[str, Any]) -> None:
    event(_outcome(tmp_path_factory.mktemp("g"), data, ".yaml"))


@pytest.mark.parametrize(("data", "outcome"), [
    ({}, "loaded"),
    ({"tube": {"model": "nonlinear", "region": {"error": [1e-6, 1e-6, 1e-6], "input": 1e-6}}},
     "loaded"),
    ({"estimation": {"slip": True, "redesign_step": 1e-4}, "run": {"steps": 250_000}},
     "loaded"),
    ({"laguerre": {"horizon": 500}, "tube": {"model": "nonlinear"}},
     "refused (nonlinear_tube)"),
    ({"tube": {"region": {"input": 0.1}}}, "refused (tube_region)"),
])
def test_the_edges_of_this_rounds_ranges(tmp_path: Path, data: dict[str, Any],
                                         outcome: str) -> None:
    """The ranges and rules that are new, at their edges: each loads or is refused by a
    rule, as any drawn file must."""
    assert _outcome(tmp_path, data, ".toml") == outcome


@pytest.mark.parametrize("text", ["\U00010000.csv", "caf\u00e9/p.csv", 'a"b\\c.csv'])
def test_to_toml_writes_any_printable_path_back(tmp_path: Path, text: str) -> None:
    """Found by the drawn files: a path of U+10000 was written as JSON's surrogate pair,
    which TOML refuses."""
    data = {"reference": {"path": text}}
    assert _outcome(tmp_path, data, ".yaml") == "loaded"
    assert load_scenario(corpus.write(tmp_path, data, ".yaml")).path_file == str(
        (tmp_path / text).resolve())
