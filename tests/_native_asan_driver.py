"""Fuzz driver for the native binding built with AddressSanitizer (tests/test_native_asan.py).

Run as ``python _native_asan_driver.py BUILD_DIR SEED CALLS`` in a child whose environment
preloads libasan: BUILD_DIR holds ``step*.so``, ``affine*.so``, ``gauge*.so``, ``funnel*.so``,
``following*.so``, ``slip*.so`` and ``facets*.so`` compiled with ``-fsanitize=address``, loaded here under their
own names beside the installed binding. Every entry point (Controller(spec), reset, step,
record_steps, step_record, step_estimating, run_linear, nominal, previous, plan, sample, run_slip; affine_into, max_affine,
max_products_into, limit_command, max_abs_difference; polar_gauge; attack; the mode machine's
Machine(design), begin_drive, begin_turn, prepare, finish, state; the slip recursion's
Recursion(...), reset, update, observe, slip, bounded, state; the facet normals'
facet_normals_into, gauge_directions_into)
receives hostile arguments from a seeded generator: empty, huge and negative sizes, wrong
dtypes, strided, read-only, NaN, mismatched lengths, wrong types and counts, and valid calls.
A refusal is any Python exception; memory errors are AddressSanitizer's to report (it aborts
the child with "ERROR: AddressSanitizer" on stderr). Prints the calls made per entry point.
"""

from __future__ import annotations

import collections
import dataclasses
import importlib.machinery
import importlib.util
import sys
from pathlib import Path
from typing import Any

import numpy as np

from rlmpc import LMPC, RobustLMPC, paper_problem
from rlmpc.control.funnel_law import CertifiedLMPC, FunnelLaw
from rlmpc.control.native import controller_spec
from rlmpc.control.qp import QPStatus
from rlmpc.control.step import GUARD_TOLERANCE, ControlStep, PlanSource
from rlmpc.model.paths import figure_eight_trajectory
from rlmpc.sets.zonotope import Zonotope

CALLS: collections.Counter[str] = collections.Counter()
STATES: collections.Counter[str] = collections.Counter()  # states reached, not calls
HUGE = (2**31 - 1, 2**31, 2**32 + 1, 2**62, 2**63 - 1, 10**8, 10**8 + 1, 10**6 + 1)


def load(folder: Path, name: str) -> Any:
    """The extension ``name*.so`` in folder, as module ``asan.<name>`` (its PyInit_<name>)."""
    path = next(folder.glob(f"{name}*.so"))
    loader = importlib.machinery.ExtensionFileLoader(f"asan.{name}", str(path))
    spec = importlib.util.spec_from_file_location(f"asan.{name}", path, loader=loader)
    assert spec is not None
    module = importlib.util.module_from_spec(spec)
    loader.exec_module(module)
    return module


def call(name: str, function: Any, *args: Any) -> Any:
    CALLS[name] += 1
    try:
        return function(*args)
    except Exception:  # noqa: BLE001 - any refusal; memory errors abort the process under ASan
        return None


def hostile_array(rng: np.random.Generator, length: int) -> Any:
    """An array meant to hold ``length`` float64 entries, or something near it."""
    kind = int(rng.integers(12))
    if kind == 0:
        return np.zeros(0)
    if kind == 1:
        return np.zeros(max(length - 1, 0))
    if kind == 2:
        return np.zeros(length + 1)
    if kind == 3:
        return np.zeros(length, dtype=np.float32)
    if kind == 4:
        return np.zeros(length, dtype=np.int64)
    if kind == 5:
        return np.zeros(2 * length)[::2]  # strided
    if kind == 6:
        frozen = np.zeros(length)
        frozen.flags.writeable = False
        return frozen
    if kind == 7:
        return np.full(length, np.nan)
    if kind == 8:
        return np.zeros(length, dtype=complex)
    if kind == 9:
        return [0.0] * min(length, 10)
    if kind == 10:
        return np.zeros((10**12, 0))  # no bytes, a huge first dimension
    return np.zeros(length)


def hostile_int(rng: np.random.Generator, value: int) -> Any:
    kind = int(rng.integers(9))
    choices: list[Any] = [value + 1, value - 1, 0, -1, float(value), None, str(value),
                          HUGE[int(rng.integers(len(HUGE)))], -HUGE[int(rng.integers(len(HUGE)))]]
    return choices[kind]


def mutate(rng: np.random.Generator, spec: dict[str, Any]) -> dict[str, Any]:
    """A copy of spec with one to three entries, at any depth, made hostile."""
    out = {k: (copy_tables(v) if isinstance(v, dict) else v) for k, v in spec.items()}
    for _ in range(int(rng.integers(1, 4))):
        table = out
        while True:  # walk down into a nested table now and then
            nested = [k for k, v in table.items() if isinstance(v, dict)]
            if not nested or rng.random() < 0.5:
                break
            key = nested[int(rng.integers(len(nested)))]
            table[key] = dict(table[key])
            table = table[key]
        if not table:
            continue
        key = list(table)[int(rng.integers(len(table)))]
        value = table[key]
        if rng.random() < 0.08:
            del table[key]
        elif isinstance(value, int):  # bools too
            table[key] = hostile_int(rng, int(value))
        elif isinstance(value, float):
            table[key] = [np.nan, np.inf, -1.0, 0.0, "x"][int(rng.integers(5))]
        elif isinstance(value, np.ndarray):
            table[key] = hostile_array(rng, value.size)
        elif isinstance(value, dict):
            table[key] = [None, 3, "spec", {}][int(rng.integers(4))]
        elif value is None:
            table[key] = [np.zeros(3), {}, 1][int(rng.integers(3))]
    return out


def copy_tables(table: dict[str, Any]) -> dict[str, Any]:
    return {k: (copy_tables(v) if isinstance(v, dict) else v) for k, v in table.items()}


def run_buffers(rng: np.random.Generator, steps: int, outputs: int) -> list[Any]:
    """The seven output buffers of run_linear (errors .. step_time), one perhaps hostile."""
    good: list[Any] = [np.zeros(max(steps, 0) * 3 + 3), np.zeros(max(steps, 0) * 3 + 3),
                       np.zeros(max(steps, 0) * outputs),
                       np.zeros(max(steps, 0) * 5, dtype=np.int32), np.zeros(max(steps, 0)),
                       np.zeros(max(steps, 0))]
    if rng.random() < 0.6:
        i = int(rng.integers(len(good)))
        good[i] = hostile_array(rng, good[i].size)
    return good


def fuzz_controller(step: Any, slip: Any, rng: np.random.Generator, spec: dict[str, Any],
                    rounds: int) -> None:
    outputs = int(spec["outputs"])
    for _ in range(rounds):
        given = spec if rng.random() < 0.25 else mutate(rng, spec)
        controller = call("Controller", step.Controller, given)
        if controller is None:
            controller = step.Controller(spec)
        e = np.array([-0.1, -0.2, -0.2])
        start = 0 if rng.random() < 0.7 else hostile_int(rng, 0)
        previous = None if rng.random() < 0.5 else hostile_array(rng, 2)
        call("reset", controller.reset, e if rng.random() < 0.7 else hostile_array(rng, 3),
             previous, start)
        for _ in range(3):
            out = np.zeros(outputs) if rng.random() < 0.7 else hostile_array(rng, outputs)
            argument = e if rng.random() < 0.7 else hostile_array(rng, 3)
            call("step", controller.step, argument, out)
        call("step", controller.step, e)  # too few arguments
        fuzz_record(controller, rng, e)
        fuzz_estimating(controller, slip, rng, e)
        steps = [0, 1, 2, 5, -1][int(rng.integers(5))] if rng.random() < 0.8 else int(
            HUGE[int(rng.integers(len(HUGE)))])
        maps = np.zeros(15) if rng.random() < 0.5 else np.zeros(15 * max(min(steps, 5), 0))
        if rng.random() < 0.3:
            maps = hostile_array(rng, maps.size)
        offsets = np.zeros(3 * max(min(steps, 5), 0))
        if rng.random() < 0.3:
            offsets = hostile_array(rng, offsets.size)
        call("run_linear", controller.run_linear, maps, offsets, steps,
             *run_buffers(rng, min(steps, 5), outputs))
        if rng.random() < 0.2:  # buffers whose lengths a wrapped steps x size would match
            huge = [2**62, 2**61, 2**63 - 2**60][int(rng.integers(3))]
            wrapped = [np.zeros(3), np.zeros(3), np.zeros(0), np.zeros(0, dtype=np.int32),
                       np.zeros(0), np.zeros(0)]
            call("run_linear", controller.run_linear, np.zeros(0), np.zeros(0), huge, *wrapped)
        call("run_linear", controller.run_linear, maps, offsets)
        call("reset", controller.reset, e, None, 0)
        fuzz_run_slip(controller, rng)
        for name in ("nominal", "previous", "plan"):
            call(name, getattr(controller, name))
        CALLS["sample"] += 1
        _ = controller.sample


def block_factory(rng: np.random.Generator) -> Any:
    """A factory of the blocks step_record writes its vectors into, now and then a hostile
    one (too few rows, the wrong width, dtype, order or type, read-only, or raising)."""
    rows = int(rng.integers(2, 8))  # small: a new block every few steps
    if rng.random() < 0.7:
        return lambda: np.empty((rows, 2))
    bad: list[Any] = [np.empty((1, 2)), np.empty((rows, 3)), np.empty(2 * rows),
                      np.empty((rows, 2), dtype=np.float32), np.empty((2, rows)).T,
                      np.zeros((rows, 2))[::-1], [[0.0, 0.0]] * rows, np.empty((0, 2))]
    readonly = np.empty((rows, 2))
    readonly.flags.writeable = False
    bad.append(readonly)
    chosen = bad[int(rng.integers(len(bad)))]

    def hostile() -> Any:
        if rng.random() < 0.2:
            raise RuntimeError("no block")
        return chosen
    return hostile


def fuzz_record(controller: Any, rng: np.random.Generator, e: np.ndarray) -> None:
    """record_steps with hostile arguments (wrong counts and types, vectors out of range,
    members too few for the codes, hostile block factories), then step_record with hostile
    measurements, across many blocks."""
    call("step_record", controller.step_record, e)  # perhaps before any record_steps
    statuses, sources = tuple(QPStatus), tuple(PlanSource)
    arguments: list[Any] = [ControlStep, statuses, sources, 2 if rng.random() < 0.5 else 3,
                            block_factory(rng), np.ndarray]
    if rng.random() < 0.4:
        i = int(rng.integers(len(arguments)))
        arguments[i] = [None, 0, tuple, (), statuses[:1], sources[:1], -1, 4, 2**40, "x",
                        list, np.float64, lambda: None][int(rng.integers(13))]
    if rng.random() < 0.1:
        arguments = arguments[:int(rng.integers(len(arguments)))]
    call("record_steps", controller.record_steps, *arguments)
    call("reset", controller.reset, e, None, 0)
    for _ in range(int(rng.integers(1, 12))):
        argument: Any = e
        if rng.random() < 0.3:
            argument = [hostile_array(rng, 3), e.reshape(1, 3), np.ascontiguousarray(e, ">f8"),
                        np.zeros(6)[::2], e.astype(np.float32), [0.1, 0.2, 0.3],
                        np.full(3, np.nan), np.full(3, 1e300), e.view(np.matrix)][
                int(rng.integers(9))]
        if isinstance(call("step_record", controller.step_record, argument), tuple):
            STATES["step_record_built"] += 1  # a ControlStep (or the bound tuple type)
    call("step_record", controller.step_record)  # too few arguments


class _NotARecursion:
    """Hands out a real recursion's capsule (or something else) without being one."""

    def __init__(self, api: Any) -> None:
        self.api = api

    def observe_api(self) -> Any:
        if isinstance(self.api, Exception):
            raise self.api
        return self.api


def fuzz_estimating(controller: Any, slip: Any, rng: np.random.Generator,
                    e: np.ndarray) -> None:
    """step_estimating with hostile recursions (none, another type, one that hands out a
    real capsule, a wrong one, or raises), measurements, reference poses, design slips,
    bands and flags, on a record bound or not, the controller reset or not."""
    recursion = slip.Recursion(0.05, 0.075, 0.2, 0.9, 0.9)
    if rng.random() < 0.8:
        recursion.reset(1.0, 1.0, 0.85, 0.85, 0.15, 0.15)
    fakes: list[Any] = [None, 3, "recursion", e, _NotARecursion(recursion.observe_api()),
                        _NotARecursion(7), _NotARecursion(RuntimeError("no api")),
                        _NotARecursion(None), slip.Recursion]
    references: list[Any] = [[0.5, 0.2, 0.1], (0.5, 0.2, 0.1), [0.5, 0.2], [0.5, 0.2, 0.1, 0.0],
                             [0.5, "x", 0.1], [10**400, 0.0, 0.0], [np.nan, np.inf, 0.0],
                             np.zeros(3), None, [True, 2**70, -1]]
    designs: list[Any] = [(0.15, 0.15), [0.1, 0.2], (0.1,), (0.1, None), (np.nan, 0.1), 0.15,
                          (2**80, 0.1)]
    bands: list[Any] = [0.0075, 0.0, -0.5, np.nan, np.inf, 1e-300, 1, "0.01", np.float64(0.02)]
    flags: list[Any] = [True, False, 1, None, np.bool_(True)]
    if rng.random() < 0.8:
        call("reset", controller.reset, e, None, 0)
    for _ in range(int(rng.integers(1, 10))):
        arguments: list[Any] = [recursion, e, [0.5, 0.2, 0.1], (0.15, 0.15), 0.0075,
                                bool(rng.random() < 0.7)]
        if rng.random() < 0.5:
            i = int(rng.integers(6))
            pool: list[Any] = [fakes, [hostile_array(rng, 3), [0.1, 0.2, 0.3],
                                       np.full(3, np.nan), np.zeros(6)[::2], None],
                               references, designs, bands, flags][i]
            arguments[i] = pool[int(rng.integers(len(pool)))]
        if rng.random() < 0.1:
            arguments = arguments[:int(rng.integers(len(arguments)))]
        else:  # the measured pose moves, so the estimate now and then leaves the band
            arguments[1] = e + rng.normal(scale=0.05, size=3) if arguments[1] is e else (
                arguments[1])
        done = call("step_estimating", controller.step_estimating, *arguments)
        if isinstance(done, tuple) and len(done) == 2:
            STATES["step_estimating_unstepped"] += 1
        elif isinstance(done, tuple):
            STATES["step_estimating_stepped"] += 1


TABLE = Zonotope(np.zeros(3), np.random.default_rng(0).normal(size=(3, 7))).gauge_table


def slip_arguments(steps: int) -> list[Any]:
    """Valid arguments of run_slip for a short run on the paper's circle (a small Z)."""
    times = 0.2 * np.arange(steps + 1)
    references = np.stack([3 * np.cos(-np.pi / 16 * times), 3 * np.sin(-np.pi / 16 * times),
                           -np.pi / 16 * times - np.pi / 2], axis=1)
    corners = np.array([[0.14, 0.14], [0.14, 0.16], [0.16, 0.14], [0.16, 0.16]])
    return [references[0].copy(), references, steps, corners,
            np.array([-2, -1, 0, 1, 3][:steps], dtype=np.int32)
            if steps <= 5 else np.zeros(steps, np.int32),
            np.array([0.05, 0.15, 0.2]), np.array([0.5, 0.5, 0.5, -20, -20, 20, 20.0]),
            np.ones(13), *TABLE.arrays(), np.zeros(3), np.eye(3), np.ones(3), 0, 0,
            np.zeros((steps + 1, 3)), np.zeros((steps, 2)), np.zeros(steps),
            np.zeros(6, np.int64), np.zeros(3), np.full((steps, 3, 2), 0.15)]


def spoil_some(rng: np.random.Generator, arguments: list[Any]) -> None:
    """Make none, one or two distinct arguments hostile in place (a second draw of one already
    made hostile would find no valid value): an index array pointing past its table, another
    array hostile, an integer hostile."""
    for i in rng.choice(len(arguments), size=int(rng.integers(0, 3)), replace=False):
        value = arguments[i]
        if isinstance(value, np.ndarray):
            if value.dtype == np.int64 and value.size and rng.random() < 0.5:
                bad = value.copy()
                bad[int(rng.integers(bad.size))] = [-1, 10**6, 2**62][int(rng.integers(3))]
                arguments[i] = bad
            else:
                arguments[i] = hostile_array(rng, value.size)
        else:
            arguments[i] = hostile_int(rng, int(value))


def fuzz_run_slip(controller: Any, rng: np.random.Generator) -> None:
    """run_slip with one or two arguments hostile (or none), on a reset controller."""
    steps = [0, 1, 3, 5][int(rng.integers(4))]
    arguments = slip_arguments(steps)
    spoil_some(rng, arguments)
    if rng.random() < 0.1:  # gauges written inside the errors
        arguments[20] = arguments[18].reshape(-1)[:steps]
    if rng.random() < 0.1:  # options of 3 dimensions, none or of a wrong shape
        arguments[23] = np.zeros((steps + int(rng.integers(0, 2)), int(rng.integers(0, 2)),
                                  int(rng.integers(1, 4))))
    call("run_slip", controller.run_slip, *arguments)
    call("run_slip", controller.run_slip, *arguments[:5])


def fuzz_gauge(gauge: Any, rng: np.random.Generator, rounds: int) -> None:
    points, offsets, neighbours, seeds, extras = TABLE.arrays()
    for _ in range(rounds):
        k = int(rng.integers(0, 6))
        parts: list[Any] = [np.zeros(k), rng.normal(size=(k, 3)), points, offsets, neighbours,
                            seeds, extras]
        for _ in range(int(rng.integers(0, 3))):
            i = int(rng.integers(len(parts)))
            if getattr(parts[i], "dtype", None) == np.int64 and rng.random() < 0.5:
                bad = parts[i].copy()
                if bad.size:
                    bad[int(rng.integers(bad.size))] = [-1, 10**6, 2**62][int(rng.integers(3))]
                parts[i] = bad
            else:
                parts[i] = hostile_array(rng, np.size(parts[i]))
        call("polar_gauge", gauge.polar_gauge, *parts)
        call("polar_gauge", gauge.polar_gauge, *parts[:4])


def funnel_arguments(steps: int) -> list[Any]:
    """Valid arguments of the funnel attack: two tube sets (a point, then a zonotope whose
    gauge climbs TABLE), each choice kind."""
    slip = slip_arguments(steps)
    options = np.full((steps, 3, 2), 0.15)
    choices = np.array([-2, -1, 0, 3, -2][:steps], dtype=np.int32) if steps <= 5 else \
        np.zeros(steps, np.int32)
    directions = TABLE.points[: TABLE.points.shape[0] // 2]
    set_of = np.ones(steps + 1, np.int64)
    set_of[0] = 0
    return [slip[0], slip[1], steps, slip[3], choices, options, slip[5],
            np.array([0.5, 0.5, 0.5, 20.0]), np.ones((2, 3)), np.full((steps, 2), 14.0),
            np.zeros((steps, 2)), np.zeros((steps, 3)), np.zeros((steps + 1, 3)), set_of,
            np.array([0, 0, directions.shape[0]], np.int64), np.ascontiguousarray(directions),
            np.zeros((2, 3)), 1, *TABLE.arrays(), np.zeros((steps + 1, 3)),
            np.zeros((steps, 2)), np.zeros(steps), np.zeros(3, np.int64), np.zeros(1)]


def fuzz_funnel(funnel: Any, rng: np.random.Generator, rounds: int) -> None:
    for _ in range(rounds):
        steps = [0, 1, 3, 5][int(rng.integers(4))]
        arguments = funnel_arguments(steps)
        spoil_some(rng, arguments)
        call("attack", funnel.attack, *arguments)
        call("attack", funnel.attack, *arguments[:7])


def vector(rng: np.random.Generator, length: int) -> Any:
    return np.ones(length) if rng.random() < 0.6 else hostile_array(rng, length)


def matrix(rng: np.random.Generator, rows: int, cols: int) -> Any:
    kind = int(rng.integers(8))
    if kind == 0:
        return np.asfortranarray(np.ones((rows, cols)))
    if kind == 1:
        return np.ones((rows + 1, cols))
    if kind == 2:
        return np.ones((rows, cols + 1))
    if kind == 3:
        return np.ones((rows, 2 * cols))[:, ::2]
    if kind == 4:
        return np.ones((rows * cols,))
    if kind == 5:
        return np.zeros((10**12, 0)) if rng.random() < 0.5 else np.zeros((0, 10**12))
    if kind == 6:
        return np.ones((rows, cols), dtype=np.float32)
    return np.ones((rows, cols))


def fuzz_affine(affine: Any, rng: np.random.Generator, rounds: int) -> None:
    for _ in range(rounds):
        rows, cols = int(rng.integers(0, 9)), int(rng.integers(1, 12))
        split = int(rng.integers(0, cols + 1))
        parts = [vector(rng, split), vector(rng, cols - split)]
        if rng.random() < 0.1:
            parts = parts * 5  # more vectors than the kernels take
        out = vector(rng, rows)
        call("affine_into", affine.affine_into, out, matrix(rng, rows, cols), vector(rng, rows),
             *parts)
        shared = np.ones(max(rows, cols))  # out aliasing a vector
        call("affine_into", affine.affine_into, shared[:rows], np.ones((rows, cols)),
             np.ones(rows), shared[:cols])
        call("max_affine", affine.max_affine, matrix(rng, rows, cols), vector(rng, rows), *parts)
        call("max_affine", affine.max_affine)
        k, n, count = int(rng.integers(0, 20)), int(rng.integers(0, 5)), int(rng.integers(0, 9))
        points = matrix(rng, k, n)
        directions = matrix(rng, n, count) if rng.random() < 0.9 else np.zeros((0, 10**12))
        call("max_products_into", affine.max_products_into, vector(rng, k), points, directions,
             bool(rng.random() < 0.5))
        m = int(rng.integers(0, 4))
        call("limit_command", affine.limit_command, vector(rng, m + int(rng.integers(0, 3))),
             vector(rng, m), vector(rng, m), vector(rng, m), vector(rng, m),
             [1e-9, np.nan, "x"][int(rng.integers(3))])
        call("max_abs_difference", affine.max_abs_difference,
             matrix(rng, count, n) if rng.random() < 0.9 else np.zeros((10**12, 0)),
             vector(rng, n), vector(rng, n))


def following_spec() -> dict[str, Any]:
    """The mode machine's constants for a robot like the paper's, as a dict."""
    from rlmpc.control.design import as_mapping
    from rlmpc.control.following_design import following_design
    from rlmpc.control.time_scaling import SpeedScaleLaw
    from rlmpc.control.turn_law import TurnLaw

    design = following_design(
        ts=0.1, wheel_radius=0.05, track_width=0.15, nominal_slip=(0.15, 0.15),
        wheel_bounds=(-16.0, 16.0), wheel_step=2.5, stop_rate=25.0, low_speed=0.18,
        top_speed=0.45, min_speed=0.2, acceleration=0.4,
        speed_law=SpeedScaleLaw(slip=0.3, lag=0.1), turn_law=TurnLaw(0.8, 2.0))
    return dict(as_mapping(design))


def following_table() -> np.ndarray:
    """A drive's path table: a straight 3 m line timed from rest to rest."""
    from rlmpc.control.path_table import drive_table
    from rlmpc.model.paths import waypoint_geometry
    from rlmpc.model.profile import SpeedLimits

    limits = SpeedLimits(wheel_speed_bounds=(-16.0, 16.0), max_acceleration=0.4,
                         min_speed=0.2, max_speed=0.45, max_turn_rate=0.9)
    return np.ascontiguousarray(drive_table(waypoint_geometry([[0.0, 0.0], [3.0, 0.0]]),
                                            limits).rows)


def fuzz_following(following: Any, rng: np.random.Generator, spec: dict[str, Any],
                   table: np.ndarray, rounds: int) -> None:
    """Machine(spec), begin_drive, begin_turn, prepare, finish and state, valid and hostile:
    poses, requests, table windows (rows, first, points, ds), previews and commands."""
    points = table.shape[0]
    for _ in range(rounds):
        machine = call("Machine", following.Machine, spec if rng.random() < 0.7
                       else mutate(rng, spec))
        if machine is None:
            continue
        call("begin_turn", machine.begin_turn, vector(rng, 2), float(rng.normal()),
             [0.5, np.nan, np.inf, "x"][int(rng.integers(4))])
        call("begin_drive", machine.begin_drive, [True, False, 0, "x"][int(rng.integers(4))])
        for _ in range(int(rng.integers(1, 60))):
            pose = [0.1, 0.0, 0.0] if rng.random() < 0.9 else vector(rng, 3)
            request = 0 if rng.random() < 0.95 else hostile_int(rng, 1)
            first = 0 if rng.random() < 0.9 else hostile_int(rng, int(rng.integers(points)))
            count = points if rng.random() < 0.9 else int(rng.integers(0, points + 3))
            start = first if isinstance(first, int) and 0 <= first < points else 0
            rows = table[start:start + count] if rng.random() < 0.9 else hostile_array(
                rng, 5 * count)
            if rng.random() < 0.02:
                rows = None
            total = points if rng.random() < 0.95 else hostile_int(rng, points)
            ds = [3.0 / (points - 1), 0.0, -1.0, np.nan, 1e-300, 1e300][
                int(rng.integers(6)) if rng.random() < 0.05 else 0]
            preview = np.zeros((8, 4)) if rng.random() < 0.95 else hostile_array(
                rng, 4 * int(rng.integers(0, 10)))
            outcome = call("prepare", machine.prepare, pose, request, rows, first, total, ds,
                           preview)
            if outcome is not None and outcome[2] is not None or rng.random() < 0.2:
                command = [1.0, 1.0] if rng.random() < 0.9 else vector(rng, 2)
                call("finish", machine.finish, command, bool(rng.random() < 0.1),
                     [False, True, "x", None][int(rng.integers(4))])
            state = call("state", machine.state)
            if isinstance(state, dict) and state["mode"] == 7:  # RLMPC_MODE_LOW_SPEED
                STATES["low_speed_mode"] += 1
def number(rng: np.random.Generator) -> Any:
    """A float, or something a real-number argument must refuse."""
    choices: list[Any] = [0.5, -1.0, 0.0, np.nan, np.inf, 1e308, 10**400, "0.5", None,
                          np.float64(0.2), True, [0.5], 2**70]
    return choices[int(rng.integers(len(choices)))] if rng.random() < 0.5 else float(
        rng.normal())


def fuzz_slip(slip: Any, rng: np.random.Generator, rounds: int) -> None:
    """The slip recursion: its constructor, reset, update and observe with hostile numbers
    and counts, and its readers."""
    for _ in range(rounds):
        count = 5 if rng.random() < 0.8 else int(rng.integers(0, 8))
        recursion = call("Recursion", slip.Recursion, *[number(rng) for _ in range(count)])
        if recursion is None:
            recursion = slip.Recursion(0.05, 0.075, 0.2, 0.9, 0.9)
        count = 6 if rng.random() < 0.8 else int(rng.integers(0, 9))
        call("Recursion.reset", recursion.reset, *[number(rng) for _ in range(count)])
        for method in ("update", "observe"):
            for _ in range(3):
                count = 8 if rng.random() < 0.8 else int(rng.integers(0, 11))
                call(f"Recursion.{method}", getattr(recursion, method),
                     *[number(rng) for _ in range(count)])
        for reader in ("slip", "bounded", "state"):
            call(f"Recursion.{reader}", getattr(recursion, reader))
        call("Recursion.slip", recursion.slip, 1)  # no argument taken


def fuzz_facets(facets: Any, rng: np.random.Generator, rounds: int) -> None:
    """The facet normals of a zonotope in R^3: hostile generators (NaN, 2 rows, strided,
    wrong dtype, empty, huge sizes) and output buffers (too short, read-only, overlapping),
    and valid calls with repeated and zero generators; the gauge directions with hostile rows,
    products and outputs."""
    for _ in range(rounds):
        p = int(rng.integers(0, 12))
        pairs = p * (p - 1) // 2
        generators = rng.normal(size=(3, p))
        if p >= 3 and rng.random() < 0.5:
            generators[:, 1] = -generators[:, 0]  # parallel: a dropped normal
            generators[:, 2] = 0.0  # a zero generator
        if rng.random() < 0.4:
            generators = [hostile_array(rng, 3 * p) if rng.random() < 0.3
                          else matrix(rng, 3, p), np.zeros((0, 2**40)),
                          np.full((3, p), np.nan)][int(rng.integers(3))]
        out = [np.empty((2 * pairs, 3)), np.empty((max(2 * pairs - 1, 0), 3)),
               np.empty((2 * pairs, 2)), np.empty(6 * pairs)][
                   int(rng.integers(4)) if rng.random() < 0.4 else 0]
        half = [np.empty((pairs, 3)), np.empty((max(pairs - 1, 0), 3)), out[:pairs],
                np.empty((pairs, 3), dtype=np.float32)][
                    int(rng.integers(4)) if rng.random() < 0.4 else 0]
        if rng.random() < 0.1:
            out.setflags(write=False)
        call("facet_normals_into", facets.facet_normals_into, out, half, generators)
        call("facet_normals_into", facets.facet_normals_into, out, half)
        k = int(rng.integers(0, 6))
        rows = [np.ones((k, 3)), hostile_array(rng, 3 * k), matrix(rng, k, 3)][
            int(rng.integers(3)) if rng.random() < 0.4 else 0]
        spread = matrix(rng, k, p) if rng.random() < 0.4 else np.ones((k, p))
        directions = [np.empty((3, k)), np.empty((3, k + 1)), np.empty((k, 3)).T,
                      np.empty(3 * k)][int(rng.integers(4)) if rng.random() < 0.4 else 0]
        call("gauge_directions_into", facets.gauge_directions_into, directions, rows, spread)


def specs() -> list[dict[str, Any]]:
    """The arrays of LMPC and robust LMPC on the paper's circle and on a figure-eight (whose
    windows are condensed at the step), with and without a wheel acceleration limit, and of
    the certified funnel law on both (with nominal tables, and without)."""
    paper = paper_problem()
    eight = dataclasses.replace(paper, model=dataclasses.replace(
        paper.model, reference=figure_eight_trajectory(6.0, 60.0, paper.model.ts)))
    limited = dataclasses.replace(paper, wheel_acceleration_limit=200.0)
    gain = RobustLMPC(paper, native=False).lqr.k
    rows = np.linspace(-0.1, 0.1, 12).reshape(4, 3)  # a funnel law of 4 nominal samples
    built = [LMPC(paper, native=False), RobustLMPC(paper, native=False),
             LMPC(limited, native=False), RobustLMPC(eight, native=False),
             CertifiedLMPC(paper, FunnelLaw(gain, rows, rows[:, :2]), native=False),
             CertifiedLMPC(eight, FunnelLaw(gain, np.zeros((0, 3)), np.zeros((0, 2))),
                           native=False)]
    return [controller_spec(c, GUARD_TOLERANCE) for c in built]


def main() -> None:
    folder, seed, calls = Path(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3])
    step, affine, slip = load(folder, "step"), load(folder, "affine"), load(folder, "slip")
    following = load(folder, "following")
    step, affine, gauge = load(folder, "step"), load(folder, "affine"), load(folder, "gauge")
    funnel = load(folder, "funnel")
    rng = np.random.default_rng(seed)
    all_specs = specs()
    rounds = max(1, calls // (20 * len(all_specs)))  # about 13 calls a round, 7 for affine
    for spec in all_specs:
        fuzz_controller(step, slip, rng, spec, rounds)
    fuzz_affine(affine, rng, rounds * len(all_specs))
    fuzz_following(following, rng, following_spec(), following_table(), rounds)
    fuzz_slip(slip, rng, rounds * len(all_specs))
    fuzz_gauge(gauge, rng, rounds * len(all_specs))
    fuzz_funnel(funnel, rng, rounds * len(all_specs))
    fuzz_facets(load(folder, "facets"), rng, rounds * len(all_specs))
    print(" ".join(f"{name}={count}" for name, count in sorted({**CALLS, **STATES}.items())))
    print(f"total={sum(CALLS.values())}")


if __name__ == "__main__":
    main()
