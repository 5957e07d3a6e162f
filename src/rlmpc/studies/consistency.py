"""The rules of a scenario that span keys, checked on the validated
:class:`~rlmpc.studies.scenario_value.Scenario`: what the JSON Schema cannot express.

Each refusal is a :class:`~rlmpc.studies.messages.ScenarioRuleError` naming its rule of
:data:`~rlmpc.studies.schema.LOADER_ONLY_RULES` (``initial_error_box``, ``slip_range``,
``nonlinear_tube``, ``buildable``). Most are checked by building what a run builds (cheap:
no tube is designed here, but for a nonlinear tube's region) with the functions of
:mod:`rlmpc.studies.build`, called through the module so that a test can count them.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .. import limits
from ..control.nonlinear_tube import region_refusal
from ..errors import ParameterError
from ..sets.remainder import RemainderRegion
from . import build
from .experiment import CONTROLLERS
from .messages import ScenarioRuleError, show_value
from .progress import progress_bar
from .scenario_value import Scenario

__all__ = ["check_consistent", "check_nonlinear_tube", "design_refusal"]

# The keys that build the reference, beside the slip spread of D from slip.
_REFERENCE_KEYS = ("path_seed", "max_speed", "figure_eight_period", "envelope_margin")


def check_nonlinear_tube(scenario: Scenario, source: str) -> None:
    """What ``tube.model = "nonlinear"`` needs, before any tube is designed: no wheel-step
    limit, no slip estimation, and a region inside E and U's feedback range (on a trajectory
    along the whole reference; its tube is certified over the speed envelope).

    One function, so that a rule lifted is lifted here alone."""
    if scenario.tube_model != "nonlinear":
        return
    head = f'{source}: tube.model = "nonlinear"'

    def refuse(message: str) -> ScenarioRuleError:
        return ScenarioRuleError(message, "nonlinear_tube")

    if scenario.wheel_acceleration is not None:
        raise refuse(f"{head} does not bound wheel steps; allowed: leave "
                     "limits.wheel_acceleration out, or tube.model = \"linear\"")
    if scenario.estimate_slip:
        raise refuse(f"{head} is certified for one slip interval; allowed: "
                     "estimation.slip = false, or tube.model = \"linear\"")
    refusal = design_refusal(scenario)
    if refusal:
        raise refuse(f"{source}: {refusal}")
    region = RemainderRegion.symmetric(scenario.tube_region[:3], [scenario.tube_region[3]] * 2)
    try:
        with np.errstate(over="raise", divide="raise", invalid="raise", under="ignore"):
            refusal = region_refusal(build.problem(scenario.at({})), region)
    except (ParameterError, FloatingPointError, OverflowError):
        return  # the problem's own error is raised, with its key, by check_consistent
    if refusal:
        shown = {"error": list(scenario.tube_region[:3]), "input": scenario.tube_region[3]}
        raise refuse(f"{source}: tube.region = {show_value(shown)}: {refusal}")


def design_refusal(scenario: Scenario) -> str:
    """Why the controller of a nonlinear tube on the circle would take minutes to build, or
    "" (on a trajectory its terminal set is the envelope design's, bounded there).

    On the circle robust LMPC with a certified tube computes the invariant feasible set of
    its QP (:mod:`rlmpc.sets.terminal`): tens of linear programs per projection, up to 20
    projections, each over the QP's polytope of at least (n + m) Np rows and n + sum_j N_j
    columns. Their size (:func:`~rlmpc.limits.feasible_set_entries`) is checked against
    :data:`~rlmpc.limits.MAX_FEASIBLE_SET_ENTRIES` from the keys alone, at every horizon of
    the grid, before anything is designed."""
    if scenario.reference_kind != "circle":
        return ""
    inputs, states = len(scenario.orders), 3
    variables = sum(scenario.orders)
    horizons = [("laguerre.horizon", scenario.horizon)] + [
        ("campaign.grid.horizon", value) for name, values in scenario.grid
        if name == "horizon" for value in values]
    for key, horizon in horizons:
        rows = (states + inputs) * horizon  # a lower bound: the QP's state and input rows
        entries = limits.feasible_set_entries(rows, variables, states)
        if entries <= limits.MAX_FEASIBLE_SET_ENTRIES:
            continue
        # the longest horizon whose programs fit, with these orders
        longest = (limits.MAX_FEASIBLE_SET_ENTRIES // (2 * (states + variables)) - states) \
            // (states + inputs)
        fits = (f"a horizon of at most {longest} with these orders" if longest >= 1
                else "lower orders")
        return (f"{key} = {horizon} with laguerre.orders = {show_value(list(scenario.orders))}"
                f": robust LMPC's invariant feasible set would solve LPs of at least "
                f"{entries:,} entries, more than {limits.MAX_FEASIBLE_SET_ENTRIES:,} "
                "(rlmpc.limits.MAX_FEASIBLE_SET_ENTRIES: minutes of work); allowed: "
                f"{fits}, or tube.model = \"linear\"")
    return ""


def _check_initial_error_box(scenario: Scenario, source: str) -> None:
    low, high = scenario.initial_error_low, scenario.initial_error_high
    if (low is None) != (high is None):
        raise ScenarioRuleError(
            f"{source}: campaign.initial_error_low and initial_error_high must be given "
            f"together, got {show_value(low)} and {show_value(high)}", "initial_error_box")
    if low is not None and high is not None and any(a > b for a, b in zip(low, high)):
        raise ScenarioRuleError(
            f"{source}: campaign.initial_error_low = {show_value(list(low))} exceeds "
            f"initial_error_high = {show_value(list(high))}; allowed: low <= high",
            "initial_error_box")


def _check_slip_range(at: Scenario, point: dict[str, Any], source: str) -> None:
    """Every slip +- the spread inside [0, 1): the model's, and the robot's off the model."""
    nominal = np.asarray(at.nominal_slip)
    if np.any(nominal - at.slip_spread < 0.0) or np.any(nominal + at.slip_spread >= 1.0):
        key = "campaign.grid.slip_spread" if "slip_spread" in point else \
            "disturbance.slip_spread"
        raise ScenarioRuleError(
            f"{source}: {key} = {at.slip_spread:g} takes the slip {nominal.tolist()} +- "
            f"{at.slip_spread:g} out of [0, 1); allowed: a spread "
            f"<= {float(min(nominal.min(), 1.0 - nominal.max())):g}", "slip_range")
    actual = nominal if at.plant_slip is None else np.asarray(at.plant_slip)
    for slip, key in [(actual, "plant.slip")] + [
            (np.asarray(event[2]), f"plant.slip_events[{i}].slip")
            for i, event in enumerate(at.slip_events)]:
        if at.plant != "linear" and (np.any(slip - at.slip_spread < 0.0)
                                     or np.any(slip + at.slip_spread >= 1.0)):
            raise ScenarioRuleError(
                f"{source}: {key} = {slip.tolist()} +- disturbance.slip_spread "
                f"{at.slip_spread:g} leaves [0, 1); allowed: a slip within "
                f"[{at.slip_spread:g}, {1.0 - at.slip_spread:g})", "slip_range")


def _build(at: Scenario, built: set[tuple[Any, ...]]) -> None:
    """Build what a run of ``at`` builds (its problem once per distinct reference and D)."""
    spread = at.slip_spread if at.disturbance_set == "slip" else None
    key = (spread, *(getattr(at, name) for name in _REFERENCE_KEYS))
    if key not in built:
        built.add(key)
        samples = build.reference_samples(at)
        if at.steps is not None and samples is not None and at.steps > samples:
            raise ParameterError(
                f"run.steps = {at.steps} is longer than the reference's {samples} samples; a "
                "run on a trajectory ends where it ends: leave steps out or lower it")
        refusal = build.run_refusal(at)  # the run's traces, before anything is allocated
        if refusal:
            raise ParameterError(refusal)
        # the controllers are not known yet (a campaign checks its own with
        # build.check_sizes): refuse only what none of them can hold
        refusals = [build.window_refusal(at, name, remedy="whatever the controllers (this QP is "
                                   "their smallest)") for name in CONTROLLERS]
        if all(refusals):
            smallest = min(CONTROLLERS, key=lambda name: build.decision_variables(at, name)[0])
            raise ParameterError(refusals[CONTROLLERS.index(smallest)])
        build.problem(at)
    build.experiment_config(at)
    if at.plant == "mujoco":
        robot = build.mujoco_robot(at)
        robot.substeps(at.ts)
        robot.check_wheel(at.wheel_radius)


def check_consistent(scenario: Scenario, source: str, progress: bool | None = False) -> None:
    """The cross-key rules, by building what a run builds.

    Invariant: each check below depends on at most one grid key (slip_spread: the slip range
    and D from slip; pole, horizon, epsilon: the experiment settings, each checked on its
    own), so checking every value of every grid axis once, with the other axes at their
    first value, covers every grid point: sum of the axis lengths builds, not their product.
    The exception is the reference, built from path_seed, max_speed, figure_eight_period and
    envelope_margin together: a combination of two of them that fails where each alone
    passes is found when its grid point runs, with the same typed error.

    A trajectory's problem designs its tube (an untimed path is re-timed for it): a grid of
    many paths designs many; ``progress`` shows a bar over the points
    (:func:`~rlmpc.studies.progress.progress_bar`).

    Raises:
        ScenarioRuleError: one line naming the file, the keys (and the grid point) and why.
    """
    _check_initial_error_box(scenario, source)
    check_nonlinear_tube(scenario, source)
    first = {name: values[0] for name, values in scenario.grid}
    points: list[dict[str, Any]] = [first]
    for name, values in scenario.grid:
        points += [{**first, name: value} for value in values[1:]]
    built: set[tuple[Any, ...]] = set()
    with progress_bar(len(points), "point", "checking the scenario", progress) as bar:
        for point in points:
            _check_point(scenario, point, source, built)
            bar.update()


def _check_point(scenario: Scenario, point: dict[str, Any], source: str,
                 built: set[tuple[Any, ...]]) -> None:
    """The rules of :func:`check_consistent` at one grid point."""
    at = scenario.at(point)
    _check_slip_range(at, point, source)
    where = f" at grid point {show_value(point)}" if point else ""
    try:
        # Floating-point trouble (values in range whose combination overflows) raises
        # here instead of printing RuntimeWarnings; underflow to 0 is harmless.
        with np.errstate(over="raise", divide="raise", invalid="raise", under="ignore"):
            _build(at, built)
    except ParameterError as e:
        raise ScenarioRuleError(f"{source}: inconsistent scenario{where}: {e}",
                                "buildable") from None
    except (FloatingPointError, OverflowError) as e:
        raise ScenarioRuleError(
            f"{source}: inconsistent scenario{where}: building the model overflows "
            f"float64 ({e}); allowed: values whose products stay finite (a smaller ts, "
            "angular_rate or radius, a larger wheel_radius)", "buildable") from None
    except ZeroDivisionError as e:  # e.g. angular_rate x ts underflows to 0
        raise ScenarioRuleError(
            f"{source}: inconsistent scenario{where}: building the model divides by a "
            f"product that underflows to 0 in float64 ({e}); allowed: values far from "
            "float64's smallest (a larger angular_rate, ts or speed)", "buildable") from None
