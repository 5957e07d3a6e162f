"""Monte Carlo campaigns: many seeded closed-loop runs of one scenario, local or on Dask.

What a campaign computes, and how each run is seeded, is its
:class:`~rlmpc.studies.campaign_spec.CampaignSpec`; :func:`run_campaign` runs it. For a
controller without a tube (LMPC, MPC) e_bar is the same controller's disturbance-free run
from the same e(0), as in :mod:`rlmpc.studies.experiment`.

Runs go to workers in chunks of contiguous runs of one grid point
(:mod:`rlmpc.studies.executors`). Each worker process builds a controller once per
(scenario at the grid point, controller) and reuses it (``reset(e0)`` starts a run); a run
records one row and, if asked, one trace (:mod:`rlmpc.studies.campaign_rows`). Each
finished chunk is written by the parent as ``parts/chunk_XXXXX.parquet``
(:mod:`rlmpc.studies.campaign_files`); a rerun with the same ``out`` skips finished
chunks, and the final store, summary (:mod:`rlmpc.studies.campaign_summary`) and figures
are rebuilt from the parts.

The store (see :mod:`rlmpc.studies.store`): a campaign holds ``out/campaign.lock`` (an OS
file lock) from before it reads ``campaign.json`` until it returns, so two campaigns never
share a folder; every part is checked against the campaign's settings and its chunk before
it is used. Worker processes end when the campaign's process dies.
"""

from __future__ import annotations

import json
import logging
import os
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .._checks import FloatArray
from ..control.adaptive import SlipAdaptiveController
from ..control.robust import RobustLMPC
from ..errors import DamagedStoreError, ParameterError
from ..model.problem import TrackingProblem
from ..sets.zonotope import Zonotope
from . import build
from .campaign_files import (
    _ENVELOPE_KEY,
    _claim,
    _finished,
    _part,
    _pyarrow,
    _read_part,
    _remove,
    _replace_into,
    _save_chunk,
    _write_json,
)
from .campaign_rows import _COMPONENTS, _row_metrics, _trace
from .campaign_spec import CampaignSpec, Chunk, initial_error, run_seed
from .campaign_summary import _merged_envelope, summary
from .executors import _connect, _dask, _local, _serial
from .experiment import (
    AnyController,
    AnyPlant,
    build_controller,
    draw_realisation,
    make_plant,
    model_plant,
)
from .scenario_value import Scenario
from .schema import GRID_KEYS
from .simulation import ClosedLoopResult, simulate
from .store import (
    FolderLock,
    describe_owner,
    make_dirs,
    remove_stray_temporaries,
    settings_digest,
)

__all__ = ["CampaignResult", "run_campaign", "run_chunk"]

_LOG = logging.getLogger(__name__)


# --- one worker process -------------------------------------------------------------------


@dataclass
class _Prepared:
    """A controller built once per process, with what its runs need."""

    controller: AnyController
    problem: TrackingProblem
    z: Zonotope
    calm: dict[tuple[float, ...], FloatArray] = field(default_factory=dict)


# Invariant: one entry per (scenario at a grid point, controller name, where the step runs)
# seen by this process; a controller is reused across runs and starts each run with reset(e0).
_CACHE: dict[tuple[Scenario, str, bool | None], _Prepared] = {}


def _prepared(scenario: Scenario, name: str, native: bool | None = None) -> _Prepared:
    key = (scenario, name, native)
    if key not in _CACHE:
        problem = build.problem(scenario)
        controller = build_controller(name, problem, build.experiment_config(scenario),
                                      native=native)
        if isinstance(controller, (RobustLMPC, SlipAdaptiveController)) and \
                name == "robust_lmpc":
            tube = controller.tube
        else:  # Z does not depend on the basis: the robust LMPC's tube, as in experiment.py
            robust = _prepared(scenario, "robust_lmpc", native).controller
            assert isinstance(robust, (RobustLMPC, SlipAdaptiveController))
            tube = robust.tube
        _CACHE[key] = _Prepared(controller, problem, tube.z)
    return _CACHE[key]


def _run(item: _Prepared, plant: AnyPlant, e0: FloatArray, steps: int,
         nominal: FloatArray | None) -> ClosedLoopResult:
    """One closed loop of :func:`rlmpc.simulate`, with the tube gauge against Z."""
    return simulate(item.controller, plant, item.problem, e0, steps,
                    tube=(item.z, item.z.facets()), nominal=nominal)


def run_chunk(chunk: Chunk, native: bool | None = None) -> dict[str, Any]:
    """Run one chunk (in a worker); return its rows, error envelopes and traces.
    ``native``: where the controllers' step runs (None: in C where it is built; False: the
    Python step, the reference the C step is checked against)."""
    scenario = chunk.scenario
    steps = build.run_steps(scenario)
    params = {key: getattr(scenario, key) for key in GRID_KEYS}
    rows: list[dict[str, Any]] = []
    envelopes: dict[str, list[FloatArray]] = {}
    traces: dict[int, list[dict[str, Any]]] = {}
    prepared = {name: _prepared(scenario, name, native) for name in chunk.controllers}
    problem = next(iter(prepared.values())).problem
    config = build.experiment_config(scenario)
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
        steps = build.run_steps(scenario)
        if len(item.calm) > 64:  # random initial errors: keep the cache small
            item.calm.clear()
        plant = model_plant(build.experiment_config(scenario), item.problem)
        item.calm[key] = simulate(item.controller, plant, item.problem, e0, steps).error
    return item.calm[key]


# --- the campaign's own process -----------------------------------------------------------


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
        results = _dask(pending, client, run_chunk)
    elif workers == 1 or len(pending) <= 1:
        results = _serial(pending, run_chunk)
    else:
        results = _local(pending, min(workers, len(pending)), run_chunk)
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
