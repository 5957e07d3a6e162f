"""A generated corpus of scenario files (valid, near the paper's values, mutated): what a file
says is what its Scenario holds, and writing a Scenario back reads to the same one.

The expectations are facts, not recorded outputs: a given key reads back as the value
written (a number as the float it denotes, a diagonal weight as that diagonal matrix);
``load(to_toml(s)) == s`` and ``load(yaml(s.as_dict())) == s``; ``to_toml`` is a fixed point
after one round; and a refused file is refused with one line naming the file. (Before the
hand-written validators were removed, this corpus was loaded by both loaders: same
Scenarios, same refusals.)"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import _scenario_corpus as corpus
import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from rlmpc.errors import ScenarioError
from rlmpc.studies.scenario import Scenario, load_scenario, to_toml

EXAMPLES = int(os.environ.get("RLMPC_FUZZ_EXAMPLES", "150"))
CORPUS = settings(max_examples=EXAMPLES, deadline=None, derandomize=True,
                  suppress_health_check=list(HealthCheck))


def _as_written(key: str, given: Any, held: Any) -> None:
    """The Scenario holds what the file gave for ``key`` (as the file writes it again)."""
    if key in ("q", "r"):
        matrix = np.diag(given) if not isinstance(given[0], list) else np.array(given)
        assert np.array_equal(np.diag(held) if not isinstance(held[0], list) else held, matrix)
    elif key == "region":
        for part, value in given.items():
            assert held[part] == value, (part, held, given)
    else:
        assert held == given, (key, held, given)
        assert type(held) is type(given) or isinstance(given, (int, list)), (key, held, given)


def _round_trips(scenario: Scenario, folder: Path) -> None:
    toml_path = folder / "again.toml"
    toml_path.write_text(to_toml(scenario))
    again = load_scenario(toml_path)
    assert again == scenario
    assert to_toml(again) == to_toml(scenario)
    yaml_path = folder / "again.yaml"
    yaml_path.write_text(yaml.safe_dump(scenario.as_dict(), sort_keys=False))
    assert load_scenario(yaml_path) == scenario


def _check(folder: Path, data: dict[str, Any], suffix: str) -> str:
    path = corpus.write(folder, data, suffix)
    try:
        scenario = load_scenario(path)
    except ScenarioError as e:
        message = str(e)
        assert "\n" not in message and message.startswith(f"{path}: "), message
        return "refused"
    written = scenario.as_dict()
    for table, content in data.items():
        for key, value in content.items():
            if key == "grid":
                assert written["campaign"]["grid"] == value
            elif key != "path":  # a path is read relative to the file, and held absolute
                _as_written(key, value, written[table][key])
    _round_trips(scenario, folder)
    return "loaded"


@CORPUS
@given(st.one_of(corpus.valid_data(), corpus.near_paper_data()),
       st.sampled_from([".toml", ".yaml"]))
def test_a_valid_file_holds_what_it_says_and_round_trips(
        tmp_path_factory: pytest.TempPathFactory, data: dict[str, Any], suffix: str) -> None:
    event(_check(tmp_path_factory.mktemp("v"), data, suffix))


@CORPUS
@given(corpus.mutated_data(), st.sampled_from([".toml", ".yaml"]))
def test_a_mutated_file_is_refused_in_one_line_or_holds_what_it_says(
        tmp_path_factory: pytest.TempPathFactory, data: dict[str, Any], suffix: str) -> None:
    event(_check(tmp_path_factory.mktemp("m"), data, suffix))


@pytest.mark.parametrize("path", sorted(
    p for p in (Path(__file__).resolve().parents[1] / "examples").iterdir()
    if p.suffix in (".toml", ".yaml")), ids=lambda p: p.name)
def test_every_example_round_trips(tmp_path: Path, path: Path) -> None:
    _round_trips(load_scenario(path), tmp_path)
