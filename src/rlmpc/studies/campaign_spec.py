"""What a campaign computes: its description, its sizes, and the seed and e(0) of each run.

A campaign is a scenario, a number of runs per grid point, the controllers and a campaign
seed. Run j (at every grid point) uses

- the realisation seed ``s_j = SeedSequence([seed, j]).generate_state(1, uint64)[0]``: the
  disturbance sequence ``draw_disturbances(D, N, s_j)`` (linear plant) or the slip sequence
  ``slip_schedule(i_nominal, plant, spread, Ts, N, s_j)`` (nonlinear plant: with no slip
  events or other slip, ``draw_slips(i_nominal, spread, N, s_j)``), exactly as
  :func:`rlmpc.run_experiment` draws them for seed s_j
  (:func:`rlmpc.studies.experiment.draw_realisation`), shared by all controllers;
  measurement noise is seeded from s_j too;
- if the scenario gives a box ``[campaign] initial_error_low/high``, an initial error drawn
  uniformly in it from ``SeedSequence([seed, j, 1])``, else the scenario's initial error.

So a run depends only on (scenario, grid point, seed, j): not on the order, the chunking of
runs into tasks (:class:`Chunk`), the executor or the number of workers; and grid points
see the same realisations (paired comparison). :class:`CampaignSpec` checks every size
against :mod:`rlmpc.limits` from counts alone, before anything is built or written.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from importlib.metadata import PackageNotFoundError, version
from typing import Any

import numpy as np

from .._checks import FloatArray
from ..errors import ParameterError
from . import build
from .experiment import CONTROLLERS
from .scenario_value import Scenario

__all__ = [
    "DEFAULT_CHUNK_SIZE",
    "DEFAULT_CONTROLLERS",
    "CampaignSpec",
    "Chunk",
    "initial_error",
    "run_seed",
]

DEFAULT_CONTROLLERS = ("robust_lmpc", "lmpc")
DEFAULT_CHUNK_SIZE = 100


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
            build.experiment_config(self.scenario)  # the scenario's own run settings and sizes
        except ParameterError as e:
            raise ParameterError(f"the campaign's scenario: {e}") from None
        # the QP windows of the controllers asked for, at every grid point's reference: a
        # refusal names the scenario's file, before any folder, file or worker is made
        build.check_sizes(self.scenario, controllers)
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
