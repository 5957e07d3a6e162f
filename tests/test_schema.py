"""The published JSON Schema of scenario files: it is what the models emit, every shipped
file names it and passes it, it documents the paper's values, and on invalid files it and
the loader agree (both refuse, or the loader refuses by a rule listed as beyond the schema)."""

from __future__ import annotations

import ast
import dataclasses
import json
import os
from pathlib import Path
from typing import Any

import _scenario_corpus as corpus
import jsonschema
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

import rlmpc
from rlmpc.cli import main
from rlmpc.errors import ScenarioError
from rlmpc.studies import schema
from rlmpc.studies.messages import ScenarioRuleError
from rlmpc.studies.scenario import Scenario, load_scenario
from rlmpc.studies.scenario_file import read_scenario_data

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"
PACKAGED = Path(rlmpc.__file__).parent / "scenarios"
SCHEMA_FILES = [EXAMPLES / "scenario.schema.json", PACKAGED / "scenario.schema.json"]
SHIPPED = sorted(p for folder in (EXAMPLES, PACKAGED) for p in folder.iterdir()
                 if p.suffix in (".toml", ".yaml", ".yml"))
def _shown(path: Path) -> str:
    """A test id for a shipped file, wherever the package is installed."""
    return ("rlmpc/scenarios/" + path.name if path.parent == PACKAGED
            else path.relative_to(ROOT).as_posix())


VALIDATOR = jsonschema.Draft202012Validator(schema.scenario_json_schema())
FUZZ_EXAMPLES = int(os.environ.get("RLMPC_FUZZ_EXAMPLES", "150"))


# --------------------------------------------------------------------------- the schema


def test_the_schema_is_a_draft_2020_12_schema_with_its_id_and_title() -> None:
    published = schema.scenario_json_schema()
    jsonschema.Draft202012Validator.check_schema(published)
    assert published["$schema"] == "https://json-schema.org/draft/2020-12/schema"
    assert published["$id"] == schema.SCHEMA_ID and published["title"]
    assert list(published["properties"]) == list(schema.TABLES)
    published["title"] = "changed"
    assert schema.scenario_json_schema()["title"] != "changed"  # a fresh copy each call


@pytest.mark.parametrize("path", SCHEMA_FILES, ids=_shown)
def test_the_committed_schema_is_the_models(path: Path,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    """The files editors read cannot go stale: each is, byte for byte, ``rlmpc schema``."""
    assert json.loads(path.read_text()) == schema.scenario_json_schema()
    assert main(["schema"]) == 0
    assert capsys.readouterr().out == path.read_text()


def test_every_key_has_a_meaning_and_every_number_a_range() -> None:
    for table, node in _tables():
        assert node.get("description"), table
        for key, fragment in node["properties"].items():
            fragment = corpus.resolve(fragment)
            assert fragment.get("description"), (table, key)
            for number in _numbers(fragment):
                assert {"minimum", "exclusiveMinimum"} & set(number), (table, key)
                if "maximum" not in number and "exclusiveMaximum" not in number:
                    assert key == "epsilon", (table, key)  # the only one unbounded above


def _tables() -> list[tuple[str, dict[str, Any]]]:
    return [(name, corpus.resolve(node)) for name, node in corpus.SCHEMA["$defs"].items()]


def _numbers(fragment: dict[str, Any]) -> list[dict[str, Any]]:
    node = corpus.resolve(fragment)
    if node.get("type") in ("number", "integer"):
        return [node]
    found = [n for branch in node.get("oneOf", []) for n in _numbers(branch)]
    return found + (_numbers(node["items"]) if "items" in node else [])


def test_each_key_fills_one_scenario_attribute() -> None:
    """The models' field names are the Scenario's attributes: every attribute but the source
    is exactly one key of one table (or a grid axis)."""
    names = [name for info in schema.ScenarioFile.model_fields.values()
             for name in info.annotation.model_fields]  # type: ignore[union-attr]
    attributes = {f.name for f in dataclasses.fields(Scenario)} - {"source"}
    assert len(names) == len(set(names)) and set(names) == attributes
    assert set(schema.GRID_KEYS) <= attributes


def test_the_documented_defaults_are_the_papers(tmp_path: Path) -> None:
    """A file of every key at its schema default loads to the paper's scenario."""
    data = {}
    for table in schema.TABLES:
        node = corpus.resolve(corpus.SCHEMA["properties"][table])
        data[table] = {key: fragment["default"] for key, fragment in node["properties"].items()
                       if "default" in fragment}
    # tube.region: read by the nonlinear tube only (tests/test_hardening_scenarios.py)
    path = corpus.write(tmp_path, data, ".toml")
    assert load_scenario(path) == Scenario()
    assert VALIDATOR.is_valid(data)


# --------------------------------------------------------------------------- shipped files


@pytest.mark.parametrize("path", SHIPPED, ids=_shown)
def test_every_shipped_file_names_and_passes_the_schema(path: Path) -> None:
    first = path.read_text().splitlines()[0]
    named = (first.removeprefix("#:schema ") if path.suffix == ".toml" else
             first.removeprefix("# yaml-language-server: $schema="))
    assert named == "./scenario.schema.json", first
    assert (path.parent / named).is_file()
    data, _, _ = read_scenario_data(path)
    errors = [e.message for e in VALIDATOR.iter_errors(data)]
    assert not errors, errors
    load_scenario(path)


def test_the_certified_example_ships_byte_for_byte() -> None:
    assert (EXAMPLES / "certified_nonlinear.toml").read_bytes() == \
        (PACKAGED / "certified_nonlinear.toml").read_bytes()


# --------------------------------------------------------------------------- agreement


def _agree(path: Path) -> str:
    """The schema refuses what the loader refuses, or the loader's reason is a rule listed
    in LOADER_ONLY_RULES; the schema never refuses what the loader takes."""
    try:
        data, _, _ = read_scenario_data(path)
    except ScenarioError:
        return "unreadable"  # a syntax error: no data for a schema to judge
    schema_refuses = not VALIDATOR.is_valid(data)
    try:
        load_scenario(path)
    except ScenarioRuleError as e:
        assert e.rule in schema.LOADER_ONLY_RULES, e.rule
        return f"both refuse ({e.rule})" if schema_refuses else f"loader only ({e.rule})"
    except ScenarioError as e:
        assert schema_refuses, (str(e), data)
        return "both refuse"
    assert not schema_refuses, [e.message for e in VALIDATOR.iter_errors(data)][:3]
    return "both accept"


AGREEMENT = settings(max_examples=FUZZ_EXAMPLES, deadline=None, derandomize=True,
                     suppress_health_check=list(HealthCheck))


@AGREEMENT
@given(corpus.mutated_data(), st.sampled_from([".toml", ".yaml"]))
def test_schema_and_loader_agree_on_mutated_files(tmp_path_factory: pytest.TempPathFactory,
                                                 data: dict[str, Any], suffix: str) -> None:
    event(_agree(corpus.write(tmp_path_factory.mktemp("m"), data, suffix)))


@AGREEMENT
@given(st.one_of(corpus.valid_data(), corpus.near_paper_data()),
       st.sampled_from([".toml", ".yaml"]))
def test_schema_and_loader_agree_on_valid_files(tmp_path_factory: pytest.TempPathFactory,
                                               data: dict[str, Any], suffix: str) -> None:
    event(_agree(corpus.write(tmp_path_factory.mktemp("v"), data, suffix)))


# One file per rule beyond the schema: the schema passes it, the loader refuses it by that rule.
BEYOND = {
    "finite": "[laguerre]\npole = nan\n",
    "float64": "[tube]\nepsilon = 1" + "0" * 400 + "\n",
    "integer": "[run]\nsteps = 10.0\n",
    "printable": '[reference]\nkind = "file"\npath = "a\\u2028b.csv"\n',
    "wheel_speed_order": "[limits]\nwheel_speed = [20.0, -20.0]\n",
    "slip_event_order": "[[plant.slip_events]]\nstart = 1.0\nend = 2.0\nslip = [0.2, 0.2]\n"
                        "[[plant.slip_events]]\nstart = 3.0\nend = 4.0\nslip = [0.2, 0.2]\n"
                        "[[plant.slip_events]]\nstart = 5.0\nend = 3.0\nslip = [0.2, 0.2]\n",
    "grid_points": "[campaign.grid]\n" + "".join(
        f"{key} = [{', '.join(['0.5'] * 40)}]\n" for key in ("slip_spread", "pole")),
    "initial_error_box": "[campaign]\ninitial_error_low = [0.0, 0.0, 0.0]\n",
    "slip_range": "[disturbance]\nslip_spread = 0.2\n",
    "tube_region": "[tube]\nregion = {input = 0.1}\n",
    "nonlinear_tube": '[tube]\nmodel = "nonlinear"\n[limits]\nwheel_acceleration = 50.0\n',
    "path_file": '[reference]\nkind = "file"\npath = "loop.csv"\n',
    "buildable": "[reference]\nangular_rate = 3.0\n",
}


def test_every_rule_beyond_the_schema_is_listed_and_tested() -> None:
    assert set(BEYOND) == set(schema.LOADER_ONLY_RULES)
    for rule in schema.LOADER_ONLY_RULES.values():
        assert rule.keys and rule.reason


@pytest.mark.parametrize("rule", sorted(BEYOND))
def test_a_rule_beyond_the_schema_refuses_what_the_schema_passes(tmp_path: Path,
                                                                rule: str) -> None:
    if rule == "path_file":
        (tmp_path / "loop.csv").symlink_to(tmp_path / "loop.csv")
    path = tmp_path / "s.toml"
    path.write_text(BEYOND[rule])
    data, _, _ = read_scenario_data(path)
    assert VALIDATOR.is_valid(data)
    with pytest.raises(ScenarioRuleError) as caught:
        load_scenario(path)
    assert caught.value.rule == rule, str(caught.value)
    assert "\n" not in str(caught.value) and str(caught.value).startswith(str(path))
    assert _agree(path) == f"loader only ({rule})"


# --------------------------------------------------------------------------- messages


@pytest.mark.parametrize(("text", "parts"), [
    (BEYOND["slip_event_order"], ["plant.slip_events[2].end = 3.0", "not after start = 5"]),
    ("[[plant.slip_events]]\nstart = 1.0\nstop = 2.0\nslip = [0.2, 0.2]\n",
     ["plant.slip_events[0] = {", "has the unknown key stop", "a table with start"]),
    ("[[plant.slip_events]]\nstart = 1.0\nslip = [0.2, 0.2]\n",
     ["plant.slip_events[0]", "has no key end"]),
    ("[weights]\nq = \"diag\"\n", ["weights.q = \"diag\"", "wrong type (string)",
                                   "(the diagonal) or a list of 3 lists"]),
    ("[weights]\nr = [[1.0, 0.0], [0.0]]\n", ["weights.r[1] = [0.0]", "has 1 elements"]),
    ("[weights]\nq = [1.0, \"2\", 3.0, 4.0]\n", ["weights.q", "has 4 elements"]),
    ("[run]\ninitial_error = [\"a\", 0.0]\n", ["run.initial_error", "has 2 elements"]),
    ("[reference]\nkind = \"file\"\npath = \"\"\n",
     ["reference.path = \"\"", "empty, too long or not printable"]),
    ("[robot]\nwheel_radius = 0.05\nbad = 1\n[laguerre]\npole = 2.0\n",
     ["unknown key robot.bad"]),  # the first error in the file's order
])
def test_a_refusal_names_the_key_path_and_what_is_allowed(tmp_path: Path, text: str,
                                                          parts: list[str]) -> None:
    path = tmp_path / "s.toml"
    path.write_text(text)
    with pytest.raises(ScenarioError) as caught:
        load_scenario(path)
    message = str(caught.value)
    assert "\n" not in message and message.startswith(f"{path}: ") and "; allowed: " in message
    for part in parts:
        assert part in message, (part, message)


def test_the_command_line_names_the_event_and_exits_2(tmp_path: Path,
                                                      capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "s.toml"
    path.write_text(BEYOND["slip_event_order"])
    assert main(["run", str(path), "--out", str(tmp_path / "res")]) == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and err[0].startswith(f"rlmpc: error: {path}: plant.slip_events[2].end")
    assert not (tmp_path / "res").exists()


def test_a_product_that_underflows_is_a_refusal_not_a_crash(tmp_path: Path) -> None:
    """One lap of a circle is 2 pi / (angular_rate Ts) samples: 5e-324 x 0.2 is 0.0."""
    path = tmp_path / "s.toml"
    path.write_text("[reference]\nangular_rate = 5e-324\n")
    with pytest.raises(ScenarioRuleError, match="underflows to 0") as caught:
        load_scenario(path)
    assert caught.value.rule == "buildable"


# --------------------------------------------------------------------------- rlmpc schema


def test_rlmpc_schema_writes_the_file_through_a_temporary_one(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "s.schema.json"
    out.write_text("old")
    assert main(["schema", "--out", str(out)]) == 0
    assert json.loads(out.read_text()) == schema.scenario_json_schema()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.schema.json"]  # no temporary left
    assert str(out) in capsys.readouterr().out


@pytest.mark.parametrize(("out", "part"), [("", "empty output file"),
                                           ("missing/s.json", "does not exist")])
def test_rlmpc_schema_refuses_a_bad_out_in_one_line(tmp_path: Path,
                                                    capsys: pytest.CaptureFixture[str],
                                                    monkeypatch: pytest.MonkeyPatch, out: str,
                                                    part: str) -> None:
    monkeypatch.chdir(tmp_path)
    assert main(["schema", "--out", out]) == 2
    captured = capsys.readouterr()
    lines = captured.err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("rlmpc: error: ") and part in lines[0]
    assert captured.out == "" and list(tmp_path.iterdir()) == []


# --------------------------------------------------------------------------- layers


def _imports(module: str) -> set[str]:
    """The modules ``module`` imports at run time (not under TYPE_CHECKING)."""
    tree = ast.parse((Path(rlmpc.__file__).parent / "studies" / f"{module}.py").read_text())
    typing_only = {id(node) for block in ast.walk(tree) if isinstance(block, ast.If)
                   and ast.unparse(block.test) == "TYPE_CHECKING"
                   for node in ast.walk(block)}
    found = set()
    for node in ast.walk(tree):
        if id(node) in typing_only:
            continue
        if isinstance(node, ast.ImportFrom):
            found.add("." * node.level + (node.module or ""))
        elif isinstance(node, ast.Import):
            found |= {alias.name for alias in node.names}
    return found


def test_imports_point_downward() -> None:
    assert _imports("schema") <= {"__future__", "copy", "functools", "itertools", "math",
                                  "dataclasses", "typing", "pydantic",
                                  "pydantic.functional_validators", "pydantic_core", "..",
                                  ".schema_rules"}
    assert _imports("schema_rules") <= {"__future__", "dataclasses", ".."}
    for module in ("scenario_file", "messages", "build", "consistency"):
        assert not {".scenario", ".build", ".consistency"} & _imports(module) - (
            {".build"} if module == "consistency" else set()), module


def test_a_rule_refusal_pickles_with_its_rule(tmp_path: Path) -> None:
    import pickle

    path = tmp_path / "s.toml"
    path.write_text(BEYOND["slip_range"])
    with pytest.raises(ScenarioRuleError) as caught:
        load_scenario(path)
    again = pickle.loads(pickle.dumps(caught.value))
    assert type(again) is ScenarioRuleError and again.rule == "slip_range"
    assert str(again) == str(caught.value)
