"""The Monte Carlo campaign's figures with the C step against the Python step, on N runs.

``rlmpc montecarlo SCENARIO --runs R --controllers robust_lmpc`` runs its runs with the C
step (the whole closed loop and the tube gauge in C) where it is built. This command runs
the campaign's first N runs (the same seeds, initial errors and realisations as the
campaign's runs 0 to N-1, :meth:`rlmpc.studies.campaign_spec.CampaignSpec.chunks`) both
ways, with :func:`rlmpc.studies.campaign.run_chunk`, and compares every figure:

- every row's figures (tube exits, violations, QP failures, fallbacks, saturated samples,
  recoveries, samples: identical; errors, worst gauge, wheel speed: to a relative 1e-10
  with an absolute floor 1e-12), the timing columns left out;
- the summary's statistics per controller (:func:`rlmpc.studies.campaign_summary.summary`:
  totals, worst run, max / p99 / p95 / median of each metric), the step times left out;
- the per-sample error and deviation envelopes drawn in envelope.png.

It prints every compared figure of both, the largest absolute and relative difference,
and exits 1 on any disagreement (0 when all agree; 2 without the C step or on bad input,
nothing compared)::

    python -m rlmpc.bench.montecarlo_agreement --runs 200
    python -m rlmpc.bench.montecarlo_agreement examples/figure_eight_linear.toml --runs 20

The Python step condenses each window in NumPy: 200 runs of the eight took 37-38 s with it
(0.8-1.2 s with the C step). The unit test (tests/test_campaign_native.py) compares 6 runs.
"""

from __future__ import annotations

import argparse
import math
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from ..control.native import NATIVE_STEP
from ..errors import RlmpcError
from ..studies import build
from ..studies.campaign import run_chunk
from ..studies.campaign_rows import TIMING_COLUMNS
from ..studies.campaign_spec import CampaignSpec
from ..studies.campaign_summary import summary
from ..studies.experiment import build_controller
from ..studies.scenario import load_scenario

__all__ = ["ABSOLUTE", "RELATIVE", "agreement", "main"]

RELATIVE, ABSOLUTE = 1e-10, 1e-12  # a float figure agrees when within ABSOLUTE + RELATIVE |x|
SCENARIO = "examples/figure_eight_linear.toml"  # from the project's root, as in the issue


def _figures(prefix: str, value: Any) -> Iterator[tuple[str, Any]]:
    """The leaves of nested dicts and lists, named by their path."""
    if isinstance(value, dict):
        for key, item in value.items():
            yield from _figures(f"{prefix}.{key}" if prefix else str(key), item)
    elif isinstance(value, (list, tuple, np.ndarray)):
        for i, item in enumerate(value):
            yield from _figures(f"{prefix}[{i}]", item)
    else:  # a NumPy scalar as the Python number it holds
        yield prefix, value.item() if isinstance(value, np.generic) else value


def _agree(native: Any, python: Any) -> tuple[bool, float, float]:
    """Whether two figures agree (integers and strings exactly, floats to the tolerance,
    NaN with NaN), and their absolute and relative difference."""
    if isinstance(python, float) or isinstance(native, float):
        a, b = float(native), float(python)
        if math.isnan(a) or math.isnan(b):
            return math.isnan(a) and math.isnan(b), 0.0, 0.0
        difference = abs(a - b)
        relative = difference / abs(b) if b != 0.0 else (0.0 if a == 0.0 else math.inf)
        return difference <= ABSOLUTE + RELATIVE * abs(b), difference, relative
    return native == python and type(native) is type(python), 0.0, 0.0


def _columns(rows: list[dict[str, Any]]) -> dict[str, list[Any]]:
    return {key: [row[key] for row in rows] for key in rows[0]}


def _untimed(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The rows without their timing columns (which differ between executions)."""
    return [{k: v for k, v in row.items() if k not in TIMING_COLUMNS} for row in rows]


def _summary_figures(spec: CampaignSpec, rows: list[dict[str, Any]],
                     halfwidths: list[np.ndarray]) -> dict[str, Any]:
    """The summary's statistics per controller, without the step-time metrics."""
    content = summary(spec, _columns(rows), halfwidths, 0.0, 0, 0)
    statistics = content["controllers"]
    for per_controller in statistics.values():
        for name in TIMING_COLUMNS:
            per_controller["metrics"].pop(name, None)
    return {"tube": content["tube"], "controllers": statistics}


def _run(spec: CampaignSpec, native: bool) -> tuple[list[dict[str, Any]], dict[str, Any], float]:
    """The campaign's chunks run with the C step (native) or the Python step: the rows,
    the envelopes merged over the chunks, and the seconds."""
    rows: list[dict[str, Any]] = []
    envelopes: dict[str, list[np.ndarray]] = {}
    tic = time.perf_counter()
    for chunk in spec.chunks():
        out = run_chunk(chunk, native=native)
        rows.extend(out["rows"])
        for name, arrays in out["envelopes"].items():
            arrays = [np.asarray(a, dtype=np.float64) for a in arrays]
            if name in envelopes:  # the min-max envelope of the chunks (one grid point)
                lo_e, hi_e, lo_d, hi_d = envelopes[name]
                arrays = [np.minimum(lo_e, arrays[0]), np.maximum(hi_e, arrays[1]),
                          np.minimum(lo_d, arrays[2]), np.maximum(hi_d, arrays[3])]
            envelopes[name] = arrays
    return rows, envelopes, time.perf_counter() - tic


def agreement(spec: CampaignSpec) -> dict[str, Any]:
    """``spec``'s runs with the C step and with the Python step and every compared figure
    (module docstring): ``figures`` (name, C, Python, agrees, absolute and relative
    difference), ``names_match`` (else ``mismatched`` names a few and nothing is compared),
    the counts and the largest differences, ``within_absolute`` (every count and string
    equal and every float within :data:`ABSOLUTE`: equal to 1e-12, not bit for bit),
    ``agrees`` (to the tolerance), and the seconds of each."""
    native_rows, native_envelopes, native_seconds = _run(spec, True)
    python_rows, python_envelopes, python_seconds = _run(spec, False)
    halfwidths = []
    for point in spec.points():  # Z of each grid point, designed once more for the summary
        at = spec.scenario.at(point)
        robust = build_controller("robust_lmpc", build.problem(at), build.experiment_config(at),
                                  native=False)
        halfwidths.append(robust.tube.z.halfwidths())
    native_leaves = list(_figures("", {"rows": _untimed(native_rows),
                                       "summary": _summary_figures(spec, native_rows, halfwidths),
                                       "envelopes": native_envelopes}))
    python_leaves = list(_figures("", {"rows": _untimed(python_rows),
                                       "summary": _summary_figures(spec, python_rows, halfwidths),
                                       "envelopes": python_envelopes}))
    out: dict[str, Any] = {"runs": spec.runs, "rows": len(native_rows),
                           "c_step_s": native_seconds, "python_step_s": python_seconds,
                           "tolerance": f"{ABSOLUTE:g} + {RELATIVE:g} |x|, counts exact"}
    if [n for n, _ in native_leaves] != [n for n, _ in python_leaves]:
        mismatched = sorted({n for n, _ in native_leaves} ^ {n for n, _ in python_leaves})
        return {**out, "names_match": False, "mismatched": mismatched[:10], "figures": [],
                "figures_compared": 0, "disagreements": 0, "bit_identical": 0,
                "largest_difference": None, "largest_difference_figure": None,
                "largest_relative_difference": None, "within_absolute": False,
                "agrees": False}
    figures, worst, worst_relative, worst_name, within = [], 0.0, 0.0, "", True
    for (name, fast), (_, slow) in zip(native_leaves, python_leaves, strict=True):
        agrees, difference, relative = _agree(fast, slow)
        if difference > worst:
            worst, worst_name = difference, name
        worst_relative = max(worst_relative, relative)
        within &= agrees and difference <= ABSOLUTE  # a count or a NaN: agrees alone
        figures.append((name, fast, slow, agrees, difference, relative))
    disagreements = sum(not f[3] for f in figures)
    return {**out, "names_match": True, "figures": figures, "figures_compared": len(figures),
            "disagreements": disagreements,
            "bit_identical": sum(f[3] and f[1] == f[2] for f in figures),
            "largest_difference": worst, "largest_difference_figure": worst_name or None,
            "largest_relative_difference": worst_relative,
            "within_absolute": within, "agrees": not disagreements}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m rlmpc.bench.montecarlo_agreement",
                                     description=__doc__.split("\n\n")[0])
    parser.add_argument("scenario", nargs="?", default=SCENARIO,
                        help=f"a scenario file (default: {SCENARIO})")
    parser.add_argument("--runs", type=int, default=200, help="runs compared (default 200)")
    parser.add_argument("--controllers", nargs="+", default=["robust_lmpc"])
    parser.add_argument("--seed", type=int, default=None,
                        help="the campaign seed (default: the scenario's campaign.seed)")
    parser.add_argument("--quiet", action="store_true",
                        help="print the disagreements and the totals only")
    args = parser.parse_args(argv)
    if not NATIVE_STEP:
        print("the C step is not built (python setup.py build_ext --inplace): nothing to "
              "compare")
        return 2
    try:
        spec = CampaignSpec(load_scenario(Path(args.scenario)), args.runs,
                            tuple(args.controllers), seed=args.seed)
    except RlmpcError as error:  # a missing file, a bad count: named, nothing run
        print(f"python -m rlmpc.bench.montecarlo_agreement: {error}")
        return 2
    print(f"{args.runs} runs of {args.scenario}, controllers "
          f"{', '.join(spec.controllers)}, seed {spec.campaign_seed}, "
          f"{len(spec.chunks())} chunks", flush=True)
    result = agreement(spec)
    print(f"C step: {result['c_step_s']:.1f} s\nPython step: {result['python_step_s']:.1f} s")
    if not result["names_match"]:
        print(f"DISAGREE: the figures differ in name: {result['mismatched']}")
        return 1
    for name, fast, slow, agrees, difference, _ in result["figures"]:
        if not agrees or not args.quiet:
            mark = "" if agrees else "   DISAGREE"
            print(f"{name}: C {fast!r}  Python {slow!r}  difference {difference:.3g}{mark}")
    print(f"{result['figures_compared']} figures compared ({result['rows']} rows); largest "
          f"difference {result['largest_difference']:.3g} "
          f"({result['largest_difference_figure'] or 'none'}), largest relative difference "
          f"{result['largest_relative_difference']:.3g}; tolerance {result['tolerance']}")
    print(f"C step {result['c_step_s']:.1f} s, Python step {result['python_step_s']:.1f} s")
    if result["disagreements"]:
        print(f"DISAGREE: {result['disagreements']} figures")
        return 1
    print("AGREE: every figure")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
