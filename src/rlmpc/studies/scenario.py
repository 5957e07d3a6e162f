"""Scenario files: one robot, slip, disturbance, constraint set, controller and run, as data.

A scenario is a TOML file (read with the standard library's ``tomllib``) or a YAML file
(``.yaml``/``.yml``, PyYAML's safe rules) whose tables are described, key by key, by the
schema of :mod:`rlmpc.studies.schema` (``rlmpc schema`` writes it as a JSON Schema for
editors). Every key is optional; a key left out takes the paper's value (Sec. V), so the
paper's scenario, ``rlmpc/scenarios/paper.toml``, spells out exactly the defaults of
:class:`~rlmpc.studies.scenario_value.Scenario` (the value a file loads to, importable from
here too).

:func:`load_scenario` reads a file in four steps, each refusing with one
:class:`~rlmpc.errors.ScenarioError` line that names the file and the key path (e.g.
``plant.slip_events[2].end``), the value and what is allowed:

1. :func:`~rlmpc.studies.scenario_file.read_scenario_data`: the text into plain data, the
   work bounded by the file's size (size, nesting, huge integers, YAML merges);
2. :func:`~rlmpc.studies.messages.validate_data`: the data through the schema's models
   (unknown keys, types, ranges), their errors translated;
3. the models into a ``Scenario`` (a path file resolved against the scenario's folder);
4. :func:`~rlmpc.studies.consistency.check_consistent`: the rules that span keys, by
   building what a run builds (:mod:`rlmpc.studies.build`, whose functions a caller uses
   the same way: ``build.problem(scenario)``, ``build.experiment_config(scenario)``, ...).

:func:`to_toml` writes a scenario back: ``load_scenario`` of it is an equal Scenario.
"""

from __future__ import annotations

import errno
import os
from importlib import resources
from pathlib import Path
from typing import Any

from .consistency import check_consistent
from .experiment import DEFAULT_TUBE_REGION
from .messages import ScenarioRuleError, show_value, validate_data
from .progress import wants_progress
from .scenario_file import abbreviated, read_scenario_data
from .scenario_value import Scenario, diagonal
from .schema import GRID_KEYS, ScenarioFile, scenario_json_schema

__all__ = ["GRID_KEYS", "Scenario", "ScenarioRuleError", "load_scenario", "paper_scenario",
           "scenario_json_schema", "to_toml"]


def _frozen(value: Any) -> Any:
    """Lists of the models as the Scenario's tuples."""
    return tuple(_frozen(entry) for entry in value) if isinstance(value, list) else value


def _read(name: str, value: Any) -> Any:
    """A validated key of the file as its Scenario attribute."""
    if name in ("q", "r"):
        return _frozen(value) if isinstance(value[0], list) else diagonal(value)
    if name == "tube_region":
        given = value.model_fields_set
        error = tuple(value.error) if "error" in given else DEFAULT_TUBE_REGION[:3]
        return (*error, value.input if "input" in given else DEFAULT_TUBE_REGION[3])
    if name == "slip_events":
        return tuple((event.start, event.end, tuple(event.slip)) for event in value)
    return _frozen(value)


def _scenario(model: ScenarioFile, data: dict[str, Any], source: str,
              base: Path | None) -> Scenario:
    """The Scenario of a validated file: its keys given, the paper's values for the rest."""
    values: dict[str, Any] = {}
    for section in model.model_fields_set:
        table = getattr(model, section)
        for name in table.model_fields_set - {"grid"}:
            values[name] = _read(name, getattr(table, name))
    if "grid" in model.campaign.model_fields_set:
        grid = model.campaign.grid
        values["grid"] = tuple((key, _frozen(getattr(grid, key)))
                               for key in data["campaign"]["grid"])  # in the file's order
    path_file = values.get("path_file")
    if path_file is not None and base is not None and not Path(path_file).is_absolute():
        try:
            values["path_file"] = str((base / path_file).resolve())  # relative to the scenario
        except (OSError, RuntimeError, ValueError) as e:  # RuntimeError: a symlink loop (3.11)
            reason = ("a symlink loop" if isinstance(e, RuntimeError)
                      or getattr(e, "errno", None) == errno.ELOOP else abbreviated(str(e), 120))
            raise ScenarioRuleError(f"{source}: reference.path = {show_value(path_file)} cannot "
                                    f"be resolved: {reason}; allowed: a regular CSV file",
                                    "path_file") from None
    return Scenario(**values, source=source)


def load_scenario(path: str | os.PathLike[str], progress: bool | None = None) -> Scenario:
    """Read and validate a TOML (``.toml``) or YAML (``.yaml``, ``.yml``) scenario file.

    Raises :class:`~rlmpc.errors.ScenarioError` (one line) for anything wrong with the path,
    the file or its content; the work is bounded by the file's size (at most
    :data:`~rlmpc.limits.MAX_FILE_BYTES`). A file of many trajectories (a grid of random
    paths) designs a tube for each while it is checked: ``progress`` shows a bar over them
    on stderr, by default (None) only when stderr is a terminal; False prints nothing.
    """
    wants_progress(progress)  # a bad argument is refused before the file is read
    data, source, file = read_scenario_data(path)
    model = validate_data(data, source)
    scenario = _scenario(model, data, source, file.parent)
    check_consistent(scenario, source, progress)
    return scenario


def paper_scenario() -> Scenario:
    """The paper's scenario, read from the file shipped with the package."""
    with resources.as_file(resources.files("rlmpc") / "scenarios" / "paper.toml") as path:
        return load_scenario(path)


def _toml_string(text: str) -> str:
    """A TOML basic string: quotes, backslashes and control characters escaped, every other
    character as itself (JSON's escapes write U+10000 and above as a surrogate pair, which
    TOML refuses)."""
    escaped = "".join(
        "\\" + char if char in '"\\' else
        f"\\u{ord(char):04x}" if ord(char) < 0x20 or ord(char) == 0x7F else char
        for char in text)
    return f'"{escaped}"'


def _toml_value(value: Any) -> str:
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k} = {_toml_value(v)}" for k, v in value.items()) + "}"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return _toml_string(value)
    if isinstance(value, float):
        return repr(value)  # shortest repr: reads back to the same float
    if isinstance(value, list):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    return str(value)


def to_toml(scenario: Scenario) -> str:
    """The scenario as a TOML file that :func:`load_scenario` reads back to an equal Scenario."""
    lines: list[str] = []
    data = scenario.as_dict()
    for section, table in data.items():
        grid = table.pop("grid", None) if section == "campaign" else None
        if table:
            lines += [f"[{section}]", *(f"{k} = {_toml_value(v)}" for k, v in table.items()), ""]
        if grid:
            lines += ["[campaign.grid]", *(f"{k} = {_toml_value(v)}" for k, v in grid.items()),
                      ""]
    return "\n".join(lines)
