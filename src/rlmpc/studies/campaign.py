"""Monte Carlo campaigns: many seeded closed-loop runs of one scenario, local or on Dask.

A campaign is a scenario, a number of runs per grid point, the controllers and a campaign
seed. Run j (at every grid point) uses

- the realisation seed ``s_j = SeedSequence([seed, j]).generate_state(1, uint64)[0]``: the
  disturbance sequence ``draw_disturbances(D, N, s_j)`` (linear plant) or the slip sequence
  ``slip_schedule(i_nominal, plant, spread, Ts, N, s_j)`` (nonlinear plant: with no slip
  events or other slip, ``draw_slips(i_nominal, spread, N, s_j)``), exactly as
  :func:`rlmpc.run_experiment` draws them for seed s_j
  (:func:`rlmpc.studies.experiment.draw_realisation`), shared by all controllers; measurement noise is seeded from s_j too;
- if the scenario gives a box ``[campaign] initial_error_low/high``, an initial error drawn
  uniformly in it from ``SeedSequence([seed, j, 1])``, else the scenario's initial error.

So a run depends only on (scenario, grid point, seed, j): not on the order, the chunking of
runs into tasks, the executor or the number of workers; and grid points see the same
realisations (paired comparison). For a controller without a tube (LMPC, MPC) e_bar is the
same controller's disturbance-free run from the same e(0), as in :mod:`rlmpc.studies.experiment`.

Runs go to workers in chunks of contiguous runs of one grid point. Each worker process builds
a controller once per (scenario at the grid point, controller) and reuses it (``reset(e0)``
starts a run). Each finished chunk is written by the parent as ``parts/chunk_XXXXX.parquet``
(temporary name, fsync, then ``os.replace``); a rerun with the same ``out`` skips finished
chunks, and the final store, summary and figures are rebuilt from the parts.

The store (see :mod:`rlmpc.studies.store`): a campaign holds ``out/campaign.lock`` (an OS file lock)
from before it reads ``campaign.json`` until it returns, so two campaigns never share a folder;
each part carries the hash of the campaign's settings and its chunk, and every part is checked
against both (and against the runs and controllers it must hold) before it is used. Worker
processes end when the campaign's process dies.
"""

from __future__ import annotations

import ctypes
import json
import logging
import math
import multiprocessing
import os
import re
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from contextlib import contextmanager
from dataclasses import dataclass, field
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any

import numpy as np

from .._checks import FloatArray
from ..control.adaptive import SlipAdaptiveController
from ..control.controller import RobustLMPC
from ..errors import CampaignError, DamagedStoreError, DependencyError, ParameterError
from ..model.problem import TrackingProblem
from ..sets.zonotope import Zonotope
from .experiment import (
    CONTROLLERS,
    AnyController,
    AnyPlant,
    build_controller,
    draw_realisation,
    make_plant,
    model_plant,
)
from .scenario import GRID_KEYS, Scenario
from .simulation import ClosedLoopResult, simulate
from .store import (
    FolderLock,
    describe_owner,
    make_dirs,
    remove_stray_temporaries,
    replace_into,
    settings_digest,
)

__all__ = [
    "DEFAULT_CONTROLLERS",
    "TIMING_COLUMNS",
    "CampaignResult",
    "CampaignSpec",
    "Chunk",
    "run_campaign",
    "run_chunk",
    "run_seed",
    "trace_path",
]

DEFAULT_CONTROLLERS = ("robust_lmpc", "lmpc")
DEFAULT_CHUNK_SIZE = 100
TIMING_COLUMNS = ("step_time_median_s", "step_time_max_s")  # differ between executions
_ENVELOPE_KEY = b"rlmpc.envelopes"
_CAMPAIGN_KEY = b"rlmpc.studies.campaign"  # settings_digest of the campaign that wrote the part
_CHUNK_KEY = b"rlmpc.chunk"  # {"index": i, "point": p} of the chunk the part holds
_PART_NAME = re.compile(r"^chunk_(\d+)\.parquet$")
_LOG = logging.getLogger(__name__)
_COMPONENTS = ("ex_m", "ey_m", "etheta_rad")


def run_seed(campaign_seed: int, run: int) -> int:
    """The realisation seed of run ``run``: independent of order, chunking and executor."""
    state = np.random.SeedSequence([campaign_seed, run]).generate_state(1, dtype=np.uint64)
    return int(state[0])


def initial_error(scenario: Scenario, campaign_seed: int, run: int) -> FloatArray:
    """e(0) of run ``run``: drawn in the scenario's box, or its fixed initial error."""
    low, high = scenario.initial_error_low, scenario.initial_error_high
    if low is None or high is None:
        return np.array(scenario.initial_error, dtype=np.float64)
    rng = np.random.default_rng(np.random.SeedSequence([campaign_seed, run, 1]))
    return rng.uniform(np.asarray(low), np.asarray(high))


@dataclass(frozen=True)
class Chunk:
    """Runs ``first <= j < stop`` of one grid point: the unit of work sent to a worker."""

    index: int
    point: int
    scenario: Scenario  # at the grid point, without the grid
    first: int
    stop: int
    controllers: tuple[str, ...]
    seed: int
    trace: tuple[int, ...] = ()  # runs of this chunk whose per-step record is kept


@dataclass(frozen=True)
class CampaignSpec:
    """What a campaign computes; saved as ``campaign.json`` and compared on resume.

    Attributes:
        scenario: the scenario, with its grid (``[campaign.grid]``) if any.
        runs: runs per grid point.
        controllers: names from :data:`rlmpc.CONTROLLERS`.
        seed: the campaign seed (the scenario's ``campaign.seed`` by default).
        chunk_size: runs per task.
        trace: run indices whose per-step records are written to ``traces/``.
    """

    scenario: Scenario
    runs: int
    controllers: tuple[str, ...] = DEFAULT_CONTROLLERS
    seed: int | None = None
    chunk_size: int = DEFAULT_CHUNK_SIZE
    trace: tuple[int, ...] = ()

    def __post_init__(self) -> None:
        # Invariant: every size is checked against rlmpc.limits here, from counts alone,
        # before a chunk, a controller or a file is made; values are echoed abbreviated.
        import itertools

        from .. import limits
        from .._checks import show

        if not isinstance(self.scenario, Scenario):
            raise ParameterError(f"scenario must be a Scenario (e.g. rlmpc.load_scenario(path)),"
                                 f" got {type(self.scenario).__name__} {show(self.scenario)}")
        runs = self.runs
        if isinstance(runs, bool) or not isinstance(runs, int) or runs < 1:
            raise ParameterError(f"runs must be an integer >= 1, got {show(runs)}")
        if runs > limits.MAX_RUNS:
            raise ParameterError(f"runs must be at most {limits.MAX_RUNS:,} per grid point "
                                 f"(rlmpc.limits), got {show(runs)}; split the campaign by seed")
        chunk = self.chunk_size
        if isinstance(chunk, bool) or not isinstance(chunk, int) or chunk < 1:
            raise ParameterError(f"chunk size must be an integer >= 1, got {show(chunk)}")
        controllers = self.controllers
        if isinstance(controllers, (str, bytes)):
            raise ParameterError(
                f"controllers must be a sequence of names, got the text {show(controllers)}; "
                f"e.g. controllers=({show(controllers)},) or ('robust_lmpc', 'lmpc')")
        try:
            # At most one name more than there are controllers is read: enough to refuse.
            controllers = tuple(itertools.islice(controllers, len(CONTROLLERS) + 1))
        except TypeError:
            raise ParameterError(
                f"controllers must be a sequence of names of {', '.join(CONTROLLERS)}, got "
                f"{show(self.controllers)}") from None
        if len(controllers) > len(CONTROLLERS):
            raise ParameterError(f"controllers name more than the {len(CONTROLLERS)} there are "
                                 f"({', '.join(CONTROLLERS)}), got {show(self.controllers)}")
        if not controllers:
            raise ParameterError(f"controllers must name at least one of {', '.join(CONTROLLERS)}")
        for name in controllers:
            if not isinstance(name, str) or name not in CONTROLLERS:
                raise ParameterError(
                    f"unknown controller {show(name)}; allowed: {', '.join(CONTROLLERS)}")
        if len(set(controllers)) != len(controllers):
            raise ParameterError(f"controllers are named twice in {show(self.controllers)}")
        object.__setattr__(self, "controllers", controllers)
        try:
            points = math.prod(len(values) for _, values in self.scenario.grid)
        except (TypeError, ValueError):
            raise ParameterError(f"scenario.grid must be pairs (key, values), got "
                                 f"{show(self.scenario.grid)}") from None
        if points > limits.MAX_GRID_POINTS:
            raise ParameterError(f"the scenario's grid has {points:,} points, more than "
                                 f"{limits.MAX_GRID_POINTS:,} (rlmpc.limits); shorten its lists")
        rows = runs * points * len(controllers)
        if rows > limits.MAX_CAMPAIGN_ROWS:
            raise ParameterError(
                f"{runs:,} runs x {points} grid point(s) x {len(controllers)} controller(s) = "
                f"{rows:,} rows, more than {limits.MAX_CAMPAIGN_ROWS:,} (rlmpc.limits); "
                "lower runs or split the campaign")
        chunks = points * -(-runs // chunk)
        if chunks > limits.MAX_CHUNKS:
            smallest = -(-runs * points // limits.MAX_CHUNKS)
            raise ParameterError(
                f"chunk size {chunk} makes {chunks:,} tasks, more than {limits.MAX_CHUNKS:,} "
                f"(rlmpc.limits); allowed: a chunk size >= {smallest}")
        trace = self.trace
        if isinstance(trace, (str, bytes)) or not isinstance(trace, (list, tuple, set, frozenset,
                                                                      range)):
            raise ParameterError(f"trace must be a sequence of run indices, got "
                                 f"{show(trace)}; e.g. trace=(0, 1)")
        if len(trace) > runs:
            raise ParameterError(f"trace names {len(trace):,} runs, more than the {runs:,} runs; "
                                 f"allowed: run indices 0 to {runs - 1}")
        for run in trace:
            if isinstance(run, bool) or not isinstance(run, int) or not 0 <= run < runs:
                raise ParameterError(f"trace run {show(run)} is not a run index; allowed: 0 to "
                                     f"{runs - 1}")
        if self.seed is None:
            object.__setattr__(self, "seed", self.scenario.campaign_seed)
        elif (isinstance(self.seed, bool) or not isinstance(self.seed, int)
              or not 0 <= self.seed <= limits.MAX_SEED):
            raise ParameterError(f"campaign seed must be an integer in [0, 2**64 - 1], got "
                                 f"{show(self.seed)}")
        try:
            self.scenario.experiment_config()  # the scenario's own run settings and sizes
        except ParameterError as e:
            raise ParameterError(f"the campaign's scenario: {e}") from None
        # the QP windows of the controllers asked for, at every grid point's reference: a
        # refusal names the scenario's file, before any folder, file or worker is made
        self.scenario.check_sizes(controllers)
        object.__setattr__(self, "trace", tuple(sorted(set(trace))))

    @property
    def campaign_seed(self) -> int:
        assert self.seed is not None  # set in __post_init__
        return self.seed

    def points(self) -> list[dict[str, Any]]:
        return self.scenario.grid_points()

    def chunks(self) -> list[Chunk]:
        out: list[Chunk] = []
        for p, point in enumerate(self.points()):
            at = self.scenario.at(point)
            for first in range(0, self.runs, self.chunk_size):
                stop = min(first + self.chunk_size, self.runs)
                trace = tuple(j for j in self.trace if first <= j < stop)
                out.append(Chunk(len(out), p, at, first, stop, self.controllers,
                                 self.campaign_seed, trace))
        return out

    def as_dict(self) -> dict[str, Any]:
        try:
            library = version("rlmpc")
        except PackageNotFoundError:
            library = "unknown"
        return {"rlmpc": library, "runs": self.runs, "controllers": list(self.controllers),
                "seed": self.campaign_seed, "chunk_size": self.chunk_size,
                "trace": list(self.trace), "scenario": self.scenario.as_dict()}


# --- one worker process -------------------------------------------------------------------


@dataclass
class _Prepared:
    """A controller built once per process, with what its runs need."""

    controller: AnyController
    problem: TrackingProblem
    z: Zonotope
    calm: dict[tuple[float, ...], FloatArray] = field(default_factory=dict)


# Invariant: one entry per (scenario at a grid point, controller name) seen by this process;
# a controller is reused across runs and starts each run with reset(e0).
_CACHE: dict[tuple[Scenario, str], _Prepared] = {}


def _prepared(scenario: Scenario, name: str) -> _Prepared:
    key = (scenario, name)
    if key not in _CACHE:
        problem = scenario.problem()
        controller = build_controller(name, problem, scenario.experiment_config())
        if isinstance(controller, (RobustLMPC, SlipAdaptiveController)) and \
                name == "robust_lmpc":
            tube = controller.tube
        else:  # Z does not depend on the basis: the robust LMPC's tube, as in experiment.py
            robust = _prepared(scenario, "robust_lmpc").controller
            assert isinstance(robust, (RobustLMPC, SlipAdaptiveController))
            tube = robust.tube
        _CACHE[key] = _Prepared(controller, problem, tube.z)
    return _CACHE[key]


def _run(item: _Prepared, plant: AnyPlant, e0: FloatArray, steps: int,
         nominal: FloatArray | None) -> ClosedLoopResult:
    """One closed loop of :func:`rlmpc.simulate`, with the tube gauge against Z."""
    return simulate(item.controller, plant, item.problem, e0, steps,
                    tube=(item.z, item.z.facets()), nominal=nominal)


def _row_metrics(result: ClosedLoopResult) -> dict[str, Any]:
    """The per-run figures of a campaign row."""
    e = result.error
    row: dict[str, Any] = {}
    for name, values in (("rms", np.sqrt(np.mean(e**2, axis=0))),
                         ("max_abs", np.max(np.abs(e), axis=0)), ("final", e[-1])):
        row.update({f"{name}_{c}": float(v) for c, v in zip(_COMPONENTS, values)})
    row.update({
        "violations": result.violations,
        "tube_exits": result.tube_exits,
        "samples": int(e.shape[0]),
        "max_tube_gauge": result.max_tube_gauge,
        "qp_failures": result.qp_failures,
        "fallbacks": result.fallbacks,
        "max_wheel_speed": result.max_wheel_speed,
        "saturated": result.saturated_samples,
        "recoveries": result.recoveries,
        "step_time_median_s": float(np.median(result.step_time)),
        "step_time_max_s": float(np.max(result.step_time)),
    })
    for name, values in result.slip_figures().items():  # NaN where unknown
        row[f"{name}_l"], row[f"{name}_r"] = (float(v) for v in values)
    return row


def _trace(run: int, name: str, result: ClosedLoopResult, nominal: FloatArray,
           ts: float) -> dict[str, Any]:
    steps = result.steps
    pad = np.full((1, 2), np.nan)
    wheels = np.vstack([result.wheel_speeds, pad])
    columns: dict[str, Any] = {
        "run": np.full(steps + 1, run), "controller": [name] * (steps + 1),
        "k": np.arange(steps + 1), "t_s": ts * np.arange(steps + 1),
    }
    for i, c in enumerate(_COMPONENTS):
        columns[f"e_{c}"] = result.error[:, i]
        columns[f"ebar_{c}"] = nominal[:, i]
    # the pose and the reference pose, so that any path can be drawn from a trace
    for i, c in enumerate(("x_m", "y_m", "theta_rad")):
        columns[f"pose_{c}"] = result.pose[:, i]
        columns[f"reference_{c}"] = result.reference[:, i]
    columns["w_l_rad_s"], columns["w_r_rad_s"] = wheels[:, 0], wheels[:, 1]
    columns["status"] = np.append(result.status, -1).astype(np.int8)
    columns["source"] = np.append(result.source, -1).astype(np.int8)
    columns["tube_gauge"] = result.tube_gauge
    for name in ("saturated", "recovered"):  # per step; the last sample has no step
        flags = getattr(result, name)
        columns[name] = np.append(flags if flags is not None else np.zeros(steps, bool), False)
    columns["step_time_s"] = np.append(result.step_time, np.nan)
    return columns


def run_chunk(chunk: Chunk) -> dict[str, Any]:
    """Run one chunk (in a worker); return its rows, error envelopes and traces."""
    scenario = chunk.scenario
    steps = scenario.run_steps()
    params = {key: getattr(scenario, key) for key in GRID_KEYS}
    rows: list[dict[str, Any]] = []
    envelopes: dict[str, list[FloatArray]] = {}
    traces: dict[int, list[dict[str, Any]]] = {}
    prepared = {name: _prepared(scenario, name) for name in chunk.controllers}
    problem = next(iter(prepared.values())).problem
    config = scenario.experiment_config()
    for run in range(chunk.first, chunk.stop):
        seed = run_seed(chunk.seed, run)
        e0 = initial_error(scenario, chunk.seed, run)
        realisation = draw_realisation(config, problem, seed, steps)
        for name, item in prepared.items():
            calm = None if item.controller.robust else _calm(scenario, item, e0)
            result = _run(item, make_plant(config, item.problem, realisation, seed), e0, steps,
                          calm)
            nominal = result.nominal
            assert nominal is not None  # the controller's own, or its calm run
            rows.append({"run": run, "point": chunk.point, "seed": seed, "controller": name,
                         **params, "plant": scenario.plant, "disturbance": scenario.disturbance,
                         **{f"e0_{c}": float(v) for c, v in zip(_COMPONENTS, e0)},
                         **_row_metrics(result)})
            errors, deviation = result.error, result.error - nominal
            if name not in envelopes:
                envelopes[name] = [errors, errors, deviation, deviation]
            else:
                lo_e, hi_e, lo_d, hi_d = envelopes[name]
                envelopes[name] = [np.minimum(lo_e, errors), np.maximum(hi_e, errors),
                                   np.minimum(lo_d, deviation), np.maximum(hi_d, deviation)]
            if run in chunk.trace:
                traces.setdefault(run, []).append(
                    _trace(run, name, result, nominal, scenario.ts))
    return {"index": chunk.index, "point": chunk.point, "rows": rows, "traces": traces,
            "envelopes": {name: [a.tolist() for a in arrays]
                          for name, arrays in envelopes.items()}}


def _calm(scenario: Scenario, item: _Prepared, e0: FloatArray) -> FloatArray:
    """The controller's disturbance-free run from e0 (its tube centre), cached per e0."""
    key = tuple(e0.tolist())
    if key not in item.calm:
        steps = scenario.run_steps()
        if len(item.calm) > 64:  # random initial errors: keep the cache small
            item.calm.clear()
        plant = model_plant(scenario.experiment_config(), item.problem)
        item.calm[key] = simulate(item.controller, plant, item.problem, e0, steps).error
    return item.calm[key]


# --- executors --------------------------------------------------------------------------


def _serial(chunks: Sequence[Chunk]) -> Iterator[dict[str, Any]]:
    for chunk in chunks:
        yield run_chunk(chunk)


# Worker processes run one thread of BLAS each: the products of a step are tiny, and threads
# that an idle-waiting BLAS keeps spinning compete with the other workers for the cores.
_SINGLE_THREADED = {name: "1" for name in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS",
                                           "MKL_NUM_THREADS")}


_PR_SET_PDEATHSIG = 1  # linux/prctl.h
_WATCH_INTERVAL_S = 0.5


def _watch_parent(parent: int) -> None:
    """Worker initializer: ignore Ctrl-C, and end this worker when the campaign's process
    ``parent`` dies.

    The worker was started with SIGINT blocked (:func:`_children_ignore_sigint`): ignoring
    it discards one that came during start-up, and only then is it unblocked.

    Invariant: a worker never outlives its campaign, even one killed with SIGKILL (it would
    hold its memory and, through it, the multiprocessing resource tracker). On Linux the kernel
    kills it (PR_SET_PDEATHSIG); everywhere a daemon thread sees the parent change and exits.
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})
    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0)
        except (OSError, AttributeError):
            pass  # the watchdog thread below still ends the worker
    if os.getppid() != parent:  # the parent died before the signal was armed
        os._exit(1)

    def watchdog() -> None:
        while os.getppid() == parent:
            time.sleep(_WATCH_INTERVAL_S)
        os._exit(1)

    threading.Thread(target=watchdog, name="rlmpc-parent-watchdog", daemon=True).start()


@contextmanager
def _children_ignore_sigint() -> Iterator[None]:
    """While open, processes started from this (main) thread start with Ctrl-C blocked, and
    ignore it from their initializer on (:func:`_watch_parent`).

    Ctrl-C is the parent's to handle: it stops the workers. A worker that saw it itself would
    die with a traceback when it came during its start-up. A blocked signal mask is inherited
    through fork and exec. Blocking it here is not enough for this process: the kernel hands
    a Ctrl-C to any thread that does not block it (a progress bar's monitor thread), and
    Python then raises KeyboardInterrupt in the main thread all the same, possibly between a
    worker's spawn and the write of its start-up data (the worker then dies with a
    traceback, never registered with the pool). So the Python handler is deferred
    too: a Ctrl-C during the spawns is recorded and raised when they are done; none is lost.
    """
    if threading.current_thread() is not threading.main_thread():
        yield  # only the main thread runs Python's signal handlers
        return
    caught: list[int] = []
    handler = signal.signal(signal.SIGINT, lambda number, frame: caught.append(number))
    previous = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, previous)  # a pending one is recorded
        signal.signal(signal.SIGINT, handler)
    if caught:
        if callable(handler):
            handler(signal.SIGINT, None)  # Python's default raises KeyboardInterrupt
        elif handler is not signal.SIG_IGN:
            raise KeyboardInterrupt


def _local(chunks: Sequence[Chunk], workers: int) -> Iterator[dict[str, Any]]:
    """Chunks on a pool of fresh local processes, at most 2 per worker queued at a time.

    The processes are spawned (not forked) so that they start with single-threaded BLAS; each
    ends when this process dies, and all end at once when the campaign stops early (Ctrl-C, a
    failed write, a dead worker) instead of finishing their chunks.
    """
    saved = {name: os.environ.get(name) for name in _SINGLE_THREADED}
    os.environ.update(_SINGLE_THREADED)
    executor = ProcessPoolExecutor(max_workers=workers,
                                   mp_context=multiprocessing.get_context("spawn"),
                                   initializer=_watch_parent, initargs=(os.getpid(),))
    stopped_early = True
    try:
        queue = list(reversed(chunks))
        running: set[Future[dict[str, Any]]] = set()
        try:
            with _children_ignore_sigint():  # the first submits spawn the workers
                while queue and len(running) < 2 * workers:
                    running.add(executor.submit(run_chunk, queue.pop()))
            while queue or running:
                while queue and len(running) < 2 * workers:
                    running.add(executor.submit(run_chunk, queue.pop()))
                done, running = wait(running, return_when=FIRST_COMPLETED)
                for future in done:
                    result = future.result()
                    yield result
        except BrokenProcessPool as e:  # from a result or from a submit after the death
            raise CampaignError(
                f"a worker process died ({e}); finished chunks are kept, rerun to resume"
            ) from None
        stopped_early = False
    finally:
        # Stopped early, running chunks' results would be dropped: do not wait for them (a
        # broken pool has terminated its workers itself).
        if stopped_early and not getattr(executor, "_broken", False):
            for process in list((getattr(executor, "_processes", None) or {}).values()):
                process.terminate()
        executor.shutdown(wait=True, cancel_futures=True)
        for name, value in saved.items():
            if value is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = value


def _connect(address: str) -> Any:
    """A client of an existing Dask distributed scheduler (the caller closes it)."""
    try:
        from distributed import Client
    except ImportError:
        raise DependencyError(
            "--scheduler needs Dask distributed; install it with: pip install 'rlmpc[dask]'"
        ) from None
    try:
        return Client(address, timeout="10s")
    except (OSError, TimeoutError, ValueError) as e:
        raise CampaignError(f"cannot reach the Dask scheduler at {address!r}: {e}") from None


def _dask(chunks: Sequence[Chunk], client: Any) -> Iterator[dict[str, Any]]:
    """Chunks on the Dask scheduler of ``client``."""
    from distributed import as_completed

    futures = [client.submit(run_chunk, chunk, pure=False) for chunk in chunks]
    for future in as_completed(futures):
        yield future.result()
        future.release()


# --- the store --------------------------------------------------------------------------


def _pyarrow() -> Any:
    try:
        import pyarrow
        import pyarrow.parquet
    except ImportError:
        raise DependencyError(
            "campaigns write Parquet and need pyarrow; install it with: "
            "pip install 'rlmpc[campaign]'"
        ) from None
    return pyarrow


_replace_into: Callable[[Path, Callable[[Path], object]], None] = replace_into


def _write_json(path: Path, content: Any) -> None:
    text = json.dumps(content, indent=2) + "\n"
    _replace_into(path, lambda p: p.write_text(text))


def _write_table(path: Path, columns: dict[str, Any], metadata: dict[bytes, bytes] | None = None
                 ) -> None:
    pa = _pyarrow()
    table = pa.table(columns)
    if metadata:
        table = table.replace_schema_metadata(metadata)
    _replace_into(path, lambda p: pa.parquet.write_table(table, p))


def _columns(rows: list[dict[str, Any]]) -> dict[str, list[Any]]:
    return {key: [row[key] for row in rows] for key in rows[0]}


def _claim(out: Path, settings: dict[str, Any]) -> bool:
    """Check that ``out`` holds this very campaign, or save its settings; True if saved now.

    Called only while holding ``out``'s lock. ``campaign.json`` is written before any part, so
    parts without it mean a damaged folder, never a fresh one.
    """
    path = out / "campaign.json"
    if not path.exists():
        finished = list((out / "parts").glob("chunk_*.parquet"))
        if finished:
            raise DamagedStoreError(
                f"{path} is missing but {out / 'parts'} holds {len(finished)} finished "
                "chunk(s); restore campaign.json, or choose another --out")
        _write_json(path, settings)
        return True
    try:
        found = json.loads(path.read_text())
    except (OSError, ValueError) as e:
        raise DamagedStoreError(f"{path} is unreadable ({_one_line(e)}); restore it, or "
                                "choose another --out") from None
    if not isinstance(found, dict):
        raise DamagedStoreError(
            f"{path} is damaged: it holds {json.dumps(found)[:40]}, not a campaign's settings; "
            "restore it, or choose another --out")
    if found != settings:
        differ = sorted(k for k in set(found) | set(settings)
                        if found.get(k) != settings.get(k))
        raise CampaignError(
            f"{out} holds another campaign (it differs in {', '.join(differ)}); rerun with "
            "the same scenario and options to resume it, or choose another --out")
    return False


def _one_line(error: BaseException) -> str:
    text = " ".join(str(error).split())
    return text if len(text) <= 160 else text[:157] + "..."


def _remove(paths: Sequence[Path]) -> None:
    """Remove files and (empty) folders, last first; what cannot be removed is left."""
    for path in reversed(paths):
        try:
            if path.is_dir():
                path.rmdir()
            else:
                path.unlink(missing_ok=True)
        except OSError:
            pass


def _open_store(out: Path, settings: dict[str, Any], chunks: Sequence[Chunk], digest: str,
                pa: Any) -> tuple[FolderLock, set[int]]:
    """Claim ``out`` for this campaign: lock it, check or save its settings, check its parts.

    Returns the held lock and the indices of the finished chunks. A start refused here leaves
    ``out`` as it was: it removes the folders, ``campaign.json`` and lock file it created.
    """
    created = make_dirs(out)
    lock = FolderLock(out)
    stale = lock.acquire()  # refused: another campaign owns out, and what we made is its
    made: list[Path] = []
    try:
        if stale is not None:
            _LOG.warning("rlmpc: %s was held by %s, which ended without releasing it; taking "
                         "it over", out, describe_owner(stale))
        remove_stray_temporaries([out, out / "parts", out / "traces"])
        if _claim(out, settings):
            made.append(out / "campaign.json")
        made += make_dirs(out / "parts")
        done = _finished(out, chunks, digest, pa)
    except BaseException:
        _remove(made)
        lock.release()
        _remove(created)
        raise
    return lock, done


@dataclass(frozen=True)
class CampaignResult:
    """Where a campaign stands after :func:`run_campaign`."""

    out: Path
    chunks: int
    chunks_done: int
    chunks_run: int  # in this call
    wall_time_s: float
    complete: bool
    written: tuple[Path, ...] = ()


def run_campaign(spec: CampaignSpec, out: str | Path, workers: int | None = None,
                 scheduler: str | None = None, progress: bool = True,
                 max_chunks: int | None = None) -> CampaignResult:
    """Run (or resume) a campaign into ``out``; finish the store when every chunk is done.

    ``workers``: local processes (default ``os.cpu_count()``; 1 runs in this process).
    ``scheduler``: address of a Dask distributed scheduler instead of local processes.
    ``max_chunks``: stop after this many new chunks (the rest is left for a rerun).

    Raises:
        CampaignLockedError: another campaign is running in ``out``.
        DamagedStoreError: ``campaign.json`` or a finished part in ``out`` is damaged.
        CampaignError: ``out`` holds another campaign, or a worker or the scheduler failed.
    """
    pa = _pyarrow()
    out = Path(out)
    workers = (os.cpu_count() or 1) if workers is None else workers
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ParameterError(f"workers must be an integer >= 1, got {workers!r}")
    chunks = spec.chunks()
    for point in spec.points():  # fail here, before writing anything, if a tube cannot be built
        _prepared(spec.scenario.at(point), "robust_lmpc")
    settings = json.loads(json.dumps(spec.as_dict()))
    digest = settings_digest(settings)
    client = _connect(scheduler) if scheduler is not None else None  # before writing anything
    try:
        lock, done = _open_store(out, settings, chunks, digest, pa)
        try:
            return _execute(spec, out, chunks, done, digest, pa, workers, client, progress,
                            max_chunks)
        finally:
            lock.release()
    finally:
        if client is not None:
            client.close()


def _execute(spec: CampaignSpec, out: Path, chunks: list[Chunk], done: set[int], digest: str,
             pa: Any, workers: int, client: Any, progress: bool,
             max_chunks: int | None) -> CampaignResult:
    """The pending chunks of a claimed store, then the final store if none is left."""
    pending = [c for c in chunks if c.index not in done]
    if max_chunks is not None:
        pending = pending[:max_chunks]
    start = time.perf_counter()
    runs_done = sum(c.stop - c.first for c in chunks if c.index in done)
    from tqdm import tqdm

    bar = tqdm(total=sum(c.stop - c.first for c in chunks), initial=runs_done, unit="run",
               file=sys.stderr, disable=not progress, smoothing=0.1, dynamic_ncols=True)
    sizes = {c.index: c.stop - c.first for c in chunks}
    if client is not None:
        results = _dask(pending, client)
    elif workers == 1 or len(pending) <= 1:
        results = _serial(pending)
    else:
        results = _local(pending, min(workers, len(pending)))
    run = 0
    try:
        for result in results:
            _save_chunk(out, result, len(spec.points()) > 1, digest)
            done.add(result["index"])
            run += 1
            bar.update(sizes[result["index"]])
    finally:
        bar.close()
    elapsed = time.perf_counter() - start
    written: tuple[Path, ...] = ()
    if len(done) == len(chunks):
        written = _finish(out, spec, chunks, pa, elapsed, run, digest)
    return CampaignResult(out, len(chunks), len(done), run, elapsed, len(done) == len(chunks),
                          written)


def _part(out: Path, index: int) -> Path:
    return out / "parts" / f"chunk_{index:05d}.parquet"


def trace_path(out: Path, run: int, point: int | None = None) -> Path:
    """``traces/run_XXXXX.parquet``, or ``run_XXXXX_point_PPP.parquet`` in a grid campaign."""
    name = f"run_{run:05d}" + ("" if point is None else f"_point_{point:03d}")
    return Path(out) / "traces" / f"{name}.parquet"


def _save_chunk(out: Path, result: dict[str, Any], grid: bool, digest: str) -> None:
    """Traces first, then the part: a part on disk means its chunk is complete.

    The part's metadata names its campaign (``digest``) and its chunk, for :func:`_read_part`.
    """
    if result["traces"]:
        make_dirs(out / "traces")
    for run, tables in result["traces"].items():
        merged = {key: np.concatenate([np.asarray(t[key]) for t in tables])
                  for key in tables[0]}
        _write_table(trace_path(out, run, result["point"] if grid else None), merged)
    envelopes = json.dumps(result["envelopes"]).encode()
    columns: dict[str, Any] = _columns(result["rows"])
    columns["seed"] = np.asarray(columns["seed"], dtype=np.uint64)  # 64-bit seeds
    label = json.dumps({"index": result["index"], "point": result["point"]}).encode()
    _write_table(_part(out, result["index"]), columns,
                 {_ENVELOPE_KEY: envelopes, _CAMPAIGN_KEY: digest.encode(), _CHUNK_KEY: label})


def _finished(out: Path, chunks: Sequence[Chunk], digest: str, pa: Any) -> set[int]:
    """The indices of the chunks whose part is in ``out/parts``, each part checked first."""
    done: set[int] = set()
    for entry in sorted((out / "parts").iterdir()):
        match = _PART_NAME.match(entry.name)
        if match is None:
            continue
        index = int(match.group(1))
        if index >= len(chunks) or entry != _part(out, index):
            raise DamagedStoreError(
                f"{entry} is no chunk of this campaign (its chunks are chunk_00000 to "
                f"{_part(out, len(chunks) - 1).name}); delete {entry} and rerun, or choose "
                "another --out")
        _read_part(pa, entry, chunks[index], digest)
        done.add(index)
    return done


def _read_part(pa: Any, path: Path, chunk: Chunk, digest: str) -> Any:
    """The table of a finished part, once checked to be chunk ``chunk`` of this campaign, whole.

    Invariant: a returned part holds exactly one row per (run of the chunk, controller), all at
    the chunk's grid point, and was written by the campaign whose settings hash is ``digest``.
    """
    redo = f"delete {path} and rerun to redo that chunk"
    try:
        table = pa.parquet.read_table(path)
        meta = table.schema.metadata or {}
        envelopes = json.loads(meta[_ENVELOPE_KEY]) if _ENVELOPE_KEY in meta else None
        label = json.loads(meta[_CHUNK_KEY]) if _CHUNK_KEY in meta else None
    except (OSError, ValueError, pa.ArrowException) as e:
        raise DamagedStoreError(f"{path} is damaged ({_one_line(e)}); {redo}") from None
    campaign = meta.get(_CAMPAIGN_KEY)
    if campaign is None:
        raise DamagedStoreError(f"{path} does not name its campaign (no settings hash in its "
                                f"metadata); {redo}")
    if campaign != digest.encode():
        found = campaign.decode(errors="replace")[:12]
        raise DamagedStoreError(
            f"{path} belongs to another campaign (settings hash {found}..., this campaign's "
            f"{digest[:12]}...); {redo}, or choose another --out")
    if label != {"index": chunk.index, "point": chunk.point}:
        raise DamagedStoreError(f"{path} is labelled as another chunk ({label}); {redo}")
    if not isinstance(envelopes, dict) or set(envelopes) != set(chunk.controllers):
        raise DamagedStoreError(f"{path} lacks the error envelopes of its controllers; {redo}")
    missing = [c for c in ("run", "point", "controller") if c not in table.column_names]
    if missing:
        raise DamagedStoreError(f"{path} lacks the column(s) {', '.join(missing)}; {redo}")
    keys = list(zip(*(table.column(c).to_pylist() for c in ("run", "point", "controller"))))
    twice = len(keys) - len(set(keys))
    if twice:
        raise DamagedStoreError(f"{path} holds {twice} duplicate row(s) (a run of a controller "
                                f"more than once); {redo}")
    wanted = {(run, chunk.point, name) for run in range(chunk.first, chunk.stop)
              for name in chunk.controllers}
    if set(keys) != wanted:
        raise DamagedStoreError(
            f"{path} holds {len(keys)} rows that are not the {len(wanted)} of runs "
            f"{chunk.first} to {chunk.stop - 1} x {', '.join(chunk.controllers)} at grid point "
            f"{chunk.point}; {redo}")
    return table


def _merged_envelope(first: list[FloatArray], second: list[FloatArray]) -> list[FloatArray]:
    """The min-max envelope of two, sample by sample; grid points whose references differ
    in length (paths of a grid) overlap on their common samples and the longer one goes on
    alone (NaN-padding, ignored by fmin and fmax)."""
    length = max(first[0].shape[0], second[0].shape[0])

    def padded(array: FloatArray) -> FloatArray:
        out = np.full((length, array.shape[1]), np.nan)
        out[:array.shape[0]] = array
        return out

    a, b = [padded(x) for x in first], [padded(x) for x in second]
    return [np.fmin(a[0], b[0]), np.fmax(a[1], b[1]), np.fmin(a[2], b[2]), np.fmax(a[3], b[3])]


def _finish(out: Path, spec: CampaignSpec, chunks: list[Chunk], pa: Any, elapsed: float,
            chunks_run: int, digest: str) -> tuple[Path, ...]:
    """runs.parquet, summary.json and the figures, from every part (each checked again)."""
    from .figures import draw_campaign_figures

    tables = [_read_part(pa, _part(out, c.index), c, digest) for c in chunks]
    for chunk, table in zip(chunks, tables):
        if not table.schema.equals(tables[0].schema, check_metadata=False):
            path = _part(out, chunk.index)
            raise DamagedStoreError(f"{path} has other columns than {_part(out, 0).name}; "
                                    f"delete {path} and rerun to redo that chunk")
    store = pa.concat_tables(tables)
    _replace_into(out / "runs.parquet", lambda p: pa.parquet.write_table(store, p))
    columns = store.to_pydict()
    envelopes: dict[str, list[FloatArray]] = {}
    for table in tables:
        for name, arrays in json.loads(table.schema.metadata[_ENVELOPE_KEY]).items():
            arrays = [np.asarray(a, dtype=np.float64) for a in arrays]
            if name in envelopes:
                arrays = _merged_envelope(envelopes[name], arrays)
            envelopes[name] = arrays
    points = spec.points()
    halfwidths = [_prepared(spec.scenario.at(p), "robust_lmpc").z.halfwidths() for p in points]
    content = summary(spec, columns, halfwidths, elapsed, chunks_run, len(chunks))
    _write_json(out / "summary.json", content)
    figures = draw_campaign_figures(envelopes, halfwidths, columns, spec.scenario.ts, out,
                                    _replace_into)
    return (out / "runs.parquet", out / "summary.json", *figures)


_METRICS = ("max_tube_gauge", "tube_exits", "rms_ex_m", "rms_ey_m", "rms_etheta_rad",
            "max_abs_ex_m", "max_abs_ey_m", "max_abs_etheta_rad", "abs_final_ex_m",
            "abs_final_ey_m", "abs_final_etheta_rad", "step_time_median_s", "step_time_max_s",
            "max_wheel_speed", "saturated", "recoveries", "plant_slip_mean_l", "plant_slip_mean_r",
            "slip_estimate_rms_error_l", "slip_estimate_rms_error_r")


def _steps_summary(scenario: Scenario, points: list[dict[str, Any]]) -> int | list[int]:
    """Samples per run: one number, or one per grid point when the grid moves the reference
    (paths of different lengths)."""
    steps = [scenario.at(point).run_steps() for point in points]
    return steps[0] if len(set(steps)) == 1 else steps


def _statistics(columns: dict[str, np.ndarray], mask: np.ndarray) -> dict[str, Any]:
    exits = columns["tube_exits"][mask]
    samples = columns["samples"][mask]
    out: dict[str, Any] = {
        "rows": int(mask.sum()),
        "totals": {
            "tube_exits": int(exits.sum()),
            "runs_with_tube_exits": int(np.sum(exits > 0)),
            "share_of_samples_outside_tube": float(exits.sum() / samples.sum()),
            "violations": int(columns["violations"][mask].sum()),
            "qp_failures": int(columns["qp_failures"][mask].sum()),
            "fallbacks": int(columns["fallbacks"][mask].sum()),
            "saturated": int(columns["saturated"][mask].sum()),
            "recoveries": int(columns["recoveries"][mask].sum()),
        },
        "worst_run": {
            "max_tube_gauge": int(columns["run"][mask][np.argmax(
                columns["max_tube_gauge"][mask])]),
        },
    }
    metrics = {}
    for metric in _METRICS:
        values = columns[metric][mask].astype(np.float64)
        values = values[np.isfinite(values)]  # a slip column is NaN where nothing is known
        if not values.size:
            continue
        metrics[metric] = {"max": float(values.max()),
                           "p99": float(np.percentile(values, 99)),
                           "p95": float(np.percentile(values, 95)),
                           "median": float(np.median(values))}
    out["metrics"] = metrics
    return out


def summary(spec: CampaignSpec, store: dict[str, list[Any]], halfwidths: list[FloatArray],
            elapsed: float, chunks_run: int, chunks: int) -> dict[str, Any]:
    """The content of summary.json: counts, totals and worst-case-first percentiles."""
    columns = {key: np.asarray(values) for key, values in store.items()}
    for c in _COMPONENTS:
        columns[f"abs_final_{c}"] = np.abs(columns[f"final_{c}"])
    names = columns["controller"]
    points = spec.points()
    scenario = spec.scenario
    content: dict[str, Any] = {
        "units": {"errors": "m, m, rad", "step_time": "s",
                  "percentiles": "max, p99, p95, median over runs"},
        "campaign": {
            "runs_per_point": spec.runs, "points": len(points), "rows": int(names.size),
            "controllers": list(spec.controllers), "seed": spec.campaign_seed,
            "plant": scenario.plant, "steps": _steps_summary(scenario, points),
            "disturbance": scenario.disturbance, "disturbance_set": scenario.disturbance_set,
            "chunks": chunks, "chunks_run_by_last_call": chunks_run,
            "wall_time_of_last_call_s": elapsed, "workers_note":
                "per-run figures do not depend on the executor; timing columns do",
        },
        "tube": [{"point": p, "params": point, "halfwidths": h.tolist()}
                 for p, (point, h) in enumerate(zip(points, halfwidths))],
        "controllers": {name: _statistics(columns, names == name) for name in spec.controllers},
    }
    if len(points) > 1:
        content["points"] = [
            {"point": p, "params": point,
             "controllers": {name: _statistics(columns, (names == name)
                                               & (columns["point"] == p))
                             for name in spec.controllers}}
            for p, point in enumerate(points)]
    return content
