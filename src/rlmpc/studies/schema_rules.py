"""What a JSON Schema cannot say about a scenario file: the rules only the loader enforces.

:data:`LOADER_ONLY_RULES` names each rule with the keys it concerns and the reason the
schema of :mod:`rlmpc.studies.schema` cannot express it; a refusal by one of them names it
(:class:`~rlmpc.studies.messages.ScenarioRuleError`). Imports nothing of rlmpc but
:mod:`rlmpc.limits`.
"""

from __future__ import annotations

from dataclasses import dataclass

from .. import limits

__all__ = ["LOADER_ONLY_RULES", "LoaderOnlyRule"]


# --- what the JSON Schema cannot say -------------------------------------------------------


@dataclass(frozen=True)
class LoaderOnlyRule:
    """A rule the loader enforces that a JSON Schema validator does not."""

    keys: tuple[str, ...]  # the key paths it concerns ("[]": any element)
    reason: str  # why the JSON Schema cannot express it


# name -> rule. The loader's refusal by one of these names it (ScenarioRuleError.rule); every
# other refusal of well-formed data is a JSON Schema refusal too (tests/test_schema.py).
LOADER_ONLY_RULES: dict[str, LoaderOnlyRule] = {
    "finite": LoaderOnlyRule(
        ("every number",), "JSON has no inf or nan, TOML and YAML do, and a JSON Schema "
        "bound does not refuse nan (every comparison with nan is false)"),
    "float64": LoaderOnlyRule(
        ("every number",), "a number must fit float64: JSON Schema's numbers are unbounded, "
        "so an integer past 1.8e308 passes a key that has no maximum"),
    "integer": LoaderOnlyRule(
        ("every integer",), "an integer is written without a decimal point: JSON Schema's "
        "\"integer\" also takes 1.0"),
    "printable": LoaderOnlyRule(
        ("reference.path",), "printable is Python's str.isprintable over all of Unicode; the "
        "schema's pattern refuses only control characters"),
    "wheel_speed_order": LoaderOnlyRule(
        ("limits.wheel_speed",), "min < max compares two entries of one list"),
    "slip_event_order": LoaderOnlyRule(
        ("plant.slip_events[].end",), "end > start compares two keys of one table"),
    "grid_points": LoaderOnlyRule(
        ("campaign.grid",), "the product of the lists' lengths is at most "
        f"{limits.MAX_GRID_POINTS:,} (rlmpc.limits.MAX_GRID_POINTS)"),
    "initial_error_box": LoaderOnlyRule(
        ("campaign.initial_error_low", "campaign.initial_error_high"),
        "given together, and low <= high entry by entry"),
    "slip_range": LoaderOnlyRule(
        ("disturbance.slip_spread", "robot.nominal_slip", "plant.slip",
         "plant.slip_events[].slip", "campaign.grid.slip_spread"),
        "every slip +- the spread stays in [0, 1): a sum of two keys"),
    "tube_region": LoaderOnlyRule(
        ("tube.region", "tube.start_box", "tube.model"), "tube.region is the nominal region "
        "the nonlinear tube is certified over, tube.start_box the starts of the funnel "
        "certificate: with another tube.model nothing reads them, and a condition between "
        "two keys of one table is beyond the schema the models publish"),
    "nonlinear_tube": LoaderOnlyRule(
        ("tube.model", "tube.region", "limits.wheel_acceleration", "estimation.slip",
         "laguerre.horizon", "laguerre.orders", "campaign.grid.horizon"),
        "tube.model = \"nonlinear\" is certified without wheel-step limit or slip "
        "estimation, over a region inside E and U's feedback range along the whole reference "
        "(computed), and on the circle its controller's invariant feasible set has linear "
        "programs of at most rlmpc.limits.MAX_FEASIBLE_SET_ENTRIES entries (a product of "
        "the horizon and the orders)"),
    "path_file": LoaderOnlyRule(
        ("reference.path",), "the path resolves, relative to the scenario file: a fact of "
        "the file system"),
    "buildable": LoaderOnlyRule(
        ("every key",), "the problem, the run settings and the MuJoCo robot build: what "
        "only building checks (feedforward inside the wheel limits, Q symmetric and R "
        "definite, the path and its file, memory, physics steps per sample, float64 "
        "overflow of products)"),
}
