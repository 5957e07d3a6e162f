"""Tables, summary and figures of an experiment (the paper's Table 1, Figures 2-5).

Everything is computed from the recorded arrays; nothing is written here except by
:func:`write_report`, which writes into a fresh temporary folder and moves each finished
file into place, so an interrupted or failed run leaves no half-written file. The paper's
rows (MATLAB on its circle) stand beside ours only on the paper's circle: a comparison on
another reference would compare different problems.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import os
import platform
import shutil
import tempfile
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any

import numpy as np

from ..control.envelope import EnvelopeTube
from ..files import TEMPORARY_PREFIX, check_folder, move_into
from ..model.problem import TrackingProblem
from ..model.reference import CircleReference
from ..sets.tube import TubeTightening
from .experiment import LABELS, ExperimentResult
from .simulation import ClosedLoopResult

__all__ = [
    "FIGURES",
    "PAPER_TABLE_1",
    "REPORT_FILES",
    "markdown_table",
    "summary",
    "table_rows",
    "terminal_table",
    "tube_lines",
    "write_report",
]

# Table 1 of the paper (MATLAB + MPT3, Core i7 2.4 GHz): s, s, s, [cm, cm, deg].
PAPER_TABLE_1: dict[str, dict[str, Any]] = {
    "lmpc": {"mean": 0.0288, "max": 0.047, "min": 0.023, "final_error": [13.3, 9.5, 5.9]},
    "robust_lmpc": {"mean": 0.052, "max": 0.084, "min": 0.045, "final_error": [11.3, 8.2, -1.5]},
}
_TO_DISPLAY = np.array([100.0, 100.0, 180.0 / np.pi])  # m, m, rad -> cm, cm, deg

FIGURES = ("fig2_trajectory.png", "fig3_wheel_speeds.png", "fig4_error_x_theta.png",
           "fig5_error_x_y.png")
REPORT_FILES = ("table1.md", "table1.csv", "summary.json", *FIGURES)  # what write_report writes


def _step_times(result: ClosedLoopResult) -> dict[str, float]:
    t = result.step_time
    return {"mean": float(t.mean()), "median": float(np.median(t)),
            "p99": float(np.percentile(t, 99)), "max": float(t.max()), "min": float(t.min())}


def _controller_summary(result: ClosedLoopResult, variables: int) -> dict[str, Any]:
    error = result.error * _TO_DISPLAY
    return {
        "decision_variables": variables,
        "step_time_s": _step_times(result),
        "final_error": error[-1].round(4).tolist(),
        "rms_error": np.sqrt(np.mean(error**2, axis=0)).round(4).tolist(),
        "max_abs_error": np.max(np.abs(error), axis=0).round(4).tolist(),
        "violations": result.violations,
        "tube_exits": result.tube_exits,
        "max_tube_gauge": result.max_tube_gauge,
        "qp_failures": result.qp_failures,
        "fallbacks": result.fallbacks,
        "mean_qp_iterations": float(result.iterations.mean()),
        "max_wheel_speed": result.max_wheel_speed,
        "saturated_samples": result.saturated_samples,
        "recoveries": result.recoveries,
        **_slip_summary(result),
    }


def _slip_summary(result: ClosedLoopResult) -> dict[str, Any]:
    """The plant's slip (its mean, if it reports one) and the estimate against it; what is
    not known is left out."""
    return {name: values.round(5).tolist() for name, values in result.slip_figures().items()
            if np.isfinite(values).any()}


def _feedback_summary(tube: TubeTightening | EnvelopeTube,
                      problem: TrackingProblem) -> dict[str, Any]:
    """U and U - K Z at the first sample; for an envelope tube also the envelope, the spread
    box W and both certificates (:mod:`rlmpc.control.envelope`)."""
    if isinstance(tube, TubeTightening):
        return {"tightened_feedback_bounds": [tube.feedback_lower[0].tolist(),
                                              tube.feedback_upper[0].tolist()],
                "feedback_bounds": [b.tolist() for b in problem.feedback_bounds]}
    lower, upper = (bound[0] for bound in problem.feedback_bounds_along(0, 1))
    return {
        "tightened_feedback_bounds": [(lower + tube.feedback_margin).tolist(),
                                      (upper - tube.feedback_margin).tolist()],
        "feedback_bounds": [lower.tolist(), upper.tolist()],
        "feedback_margin_K_Z": tube.feedback_margin.tolist(),
        "envelope": {"speed": list(tube.envelope.speed),
                     "turn_rate": list(tube.envelope.turn_rate)},
        "spread_halfwidths": tube.spread.tolist(),
        "spread_covered": tube.spread_covered,
        "fixed_point_iterations": tube.iterations,
        "vertex_max_violation": tube.vertex_margin,
        "vertex_facets_checked": sum(check.facets for check in tube.vertex_checks),
    }


def _certification_summary(experiment: ExperimentResult) -> dict[str, Any]:
    """What the tube is certified on: "linear" (the error model with d in D) or "nonlinear"
    (the slipping robot over the region R), with the remainder, the region, the terminal set
    and their certificates for the latter."""
    certified = experiment.certified
    if experiment.funnel is not None:  # the "certified" controller's; Z above is the linear
        # tube of robust LMPC and tube MPC, certified on the error model with d in D
        return {"certified_on": "nonlinear", "certified_controller": "certified",
                "certificate": experiment.funnel.summary()}
    if certified is None:
        return {"certified_on": "linear"}
    content = certified.summary()
    content.pop("z_halfwidths")  # the same Z as "halfwidths"
    content["fixed_point_certificate"] = content.pop("certificate")
    if experiment.invariant is not None:  # rows e_bar_1 in C: recursive feasibility
        content["invariant_feasible_set"] = experiment.invariant.as_dict()
    return content


def _reference_summary(problem: TrackingProblem) -> dict[str, Any]:
    reference = problem.model.reference
    if not problem.model.time_varying:
        # the paper's circle, whatever file it came from: x = 3 cos(pi t/16), y = -3 sin(pi t/16)
        return {"kind": "circle", "speed": reference.speed, "turn_rate": reference.turn_rate,
                "paper_circle": reference == CircleReference()}
    speeds, turn_rates = reference.velocities(0, reference.steps)  # type: ignore[attr-defined]
    return {"kind": getattr(reference, "name", "") or "trajectory", "paper_circle": False,
            "samples": int(reference.steps),  # type: ignore[attr-defined]
            "closed": bool(getattr(reference, "closed", False)),
            "speed_range": [float(speeds.min()), float(speeds.max())],
            "turn_rate_range": [float(turn_rates.min()), float(turn_rates.max())]}


def summary(experiment: ExperimentResult) -> dict[str, Any]:
    """The content of summary.json."""
    tube = experiment.tube
    rpi = tube.rpi
    config = experiment.config
    problem = experiment.problem
    versions = {}
    for module in ("numpy", "scipy", "daqp", "matplotlib"):
        try:
            versions[module] = version(module)
        except PackageNotFoundError:
            versions[module] = "unknown"
    return {
        "units": {"final_error": "[cm, cm, deg]", "rms_error": "[cm, cm, deg]",
                  "tube.halfwidths": "[m, m, rad]", "step_time_s": "s"},
        "config": {
            "plant": config.plant, "steps": config.steps, "seed": config.seed,
            "disturbance": config.disturbance, "slip_spread": config.slip_spread,
            "disturbance_set": config.disturbance_set,
            "disturbance_halfwidths": problem.disturbance.halfwidths().tolist(),
            "initial_error": list(config.initial_error), "epsilon": config.epsilon,
            "discretisation": config.discretisation, "pole": config.pole,
            "orders": list(config.orders), "horizon": config.horizon,
            "wheel_acceleration_limit": problem.wheel_acceleration_limit,
            "plant_spec": dataclasses.asdict(config.plant_spec),
            "mujoco": dataclasses.asdict(config.mujoco) if config.plant == "mujoco" else None,
            "estimate_slip": config.estimate_slip, "forgetting": config.forgetting,
            "redesign_step": config.redesign_step,
            "tube_model": config.tube_model, "tube_region": list(config.tube_region),
            "tube_start_box": list(config.tube_start_box),
        },
        "tube": {
            "s": rpi.s,
            "alpha": rpi.alpha,
            "epsilon": rpi.epsilon,
            "epsilon_bound": rpi.epsilon_bound,
            "halfwidths": tube.z.halfwidths().tolist(),
            "invariant": tube.check.invariant,
            "invariance_max_violation": tube.check.max_violation,
            "facets_checked": tube.check.facets,
            "invariance_method": tube.check.method,
            "flat_disturbance": problem.disturbance.affine_rank() < problem.disturbance.dim,
            "flat_inflation": rpi.inflation,
            "inflation_halfwidths": rpi.inflation_halfwidths.tolist(),
            "gain_K": tube.gain.tolist(),
            "spectral_radius_A_K": float(np.max(np.abs(np.linalg.eigvals(tube.closed_loop)))),
            "tightened_error_bounds": tube.error_upper.tolist(),
            **_feedback_summary(tube, problem),
            **_certification_summary(experiment),
        },
        "reference": _reference_summary(problem),
        "controllers": {
            name: _controller_summary(result, experiment.decision_variables[name])
            for name, result in experiment.results.items()
        },
        "paper_table_1": PAPER_TABLE_1,
        "machine": {"processor": _cpu_model(), "cores": os.cpu_count(),
                    "python": platform.python_version(), "versions": versions},
    }


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


TABLE_COLUMNS = (
    "controller", "source", "decision_variables", "mean_s", "max_s", "min_s", "median_s",
    "p99_s", "final_ex_cm", "final_ey_cm", "final_etheta_deg", "rms_ex_cm", "rms_ey_cm",
    "rms_etheta_deg", "max_ex_cm", "max_ey_cm", "max_etheta_deg", "violations",
    "tube_exits", "qp_failures", "fallbacks", "max_wheel_speed", "saturated", "recoveries",
)


def on_paper_circle(content: dict[str, Any]) -> bool:
    """Whether ``content`` (:func:`summary`) tracks the paper's circle, the reference of its
    Table 1 (a summary without the flag is from a version that did not record it: no)."""
    return bool(content.get("reference", {}).get("paper_circle", False))


def table_rows(content: dict[str, Any]) -> list[dict[str, Any]]:
    """Rows of Table 1: ours (this machine), then, on the paper's circle, the paper's two."""
    rows = []
    for name, c in content["controllers"].items():
        t = c["step_time_s"]
        rows.append({
            "controller": LABELS[name], "source": "rlmpc (this machine)",
            "decision_variables": c["decision_variables"],
            "mean_s": t["mean"], "max_s": t["max"], "min_s": t["min"], "median_s": t["median"],
            "p99_s": t["p99"],
            **dict(zip(("final_ex_cm", "final_ey_cm", "final_etheta_deg"), c["final_error"])),
            **dict(zip(("rms_ex_cm", "rms_ey_cm", "rms_etheta_deg"), c["rms_error"])),
            **dict(zip(("max_ex_cm", "max_ey_cm", "max_etheta_deg"), c["max_abs_error"])),
            "violations": c["violations"], "tube_exits": c["tube_exits"],
            "qp_failures": c["qp_failures"], "fallbacks": c["fallbacks"],
            "max_wheel_speed": c["max_wheel_speed"], "saturated": c["saturated_samples"],
            "recoveries": c["recoveries"],
        })
    for name, p in PAPER_TABLE_1.items() if on_paper_circle(content) else ():
        row: dict[str, Any] = {key: "" for key in TABLE_COLUMNS}
        row.update({
            "controller": LABELS[name], "source": "paper (MATLAB + MPT3, Core i7 2.4 GHz)",
            "decision_variables": 4, "mean_s": p["mean"], "max_s": p["max"], "min_s": p["min"],
            **dict(zip(("final_ex_cm", "final_ey_cm", "final_etheta_deg"), p["final_error"])),
        })
        rows.append(row)
    return rows


def _format(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:.3g}" if abs(value) < 1e-2 and value != 0.0 else f"{value:.4g}"
    return str(value)


def markdown_table(rows: list[dict[str, Any]]) -> str:
    """Table 1 as Markdown: the paper's columns first, then ours."""
    header = ("| controller | source | vars | mean (s) | max (s) | min (s) | median (s) | p99 (s) "
              "| final error [cm, cm, deg] | RMS error [cm, cm, deg] | violations | tube exits "
              "| QP failures | fallbacks | max wheel (rad/s) | saturated | recoveries |")
    lines = [header, "|" + "---|" * (header.count("|") - 1)]
    for r in rows:
        final = [r["final_ex_cm"], r["final_ey_cm"], r["final_etheta_deg"]]
        rms = [r["rms_ex_cm"], r["rms_ey_cm"], r["rms_etheta_deg"]]
        cells = [r["controller"], r["source"], r["decision_variables"], r["mean_s"], r["max_s"],
                 r["min_s"], r["median_s"], r["p99_s"],
                 "[" + ", ".join(_format(v) for v in final) + "]",
                 "" if rms[0] == "" else "[" + ", ".join(_format(v) for v in rms) + "]",
                 r["violations"], r["tube_exits"], r["qp_failures"], r["fallbacks"],
                 r["max_wheel_speed"], r["saturated"], r["recoveries"]]
        lines.append("| " + " | ".join(_format(c) for c in cells) + " |")
    return "\n".join(lines) + "\n"


def tube_lines(tube: dict[str, Any]) -> str:
    """The tube of a summary (its ``"tube"`` entry) in a few terminal lines: Z, and where
    they apply the region it is certified over on the slipping robot and the envelope."""
    lines = [f"tube: s = {tube['s']}, alpha = {tube['alpha']:.3g}, "
             f"half-widths = {[round(h, 5) for h in tube['halfwidths']]} (m, m, rad), "
             f"invariant = {tube['invariant']}"]
    if "certificate" in tube:  # the funnel certificate of the "certified" controller
        proof = tube["certificate"]
        handoff = (f"handoff at sample {proof['handoff_sample']}" if "handoff_sample" in proof
                   else f"period {proof['period_samples']} samples")
        lines.append(f"certified controller: {proof['kind']} on the slipping robot, slip "
                     f"+-{proof['slip_spread']:g}, {handoff}; margins to E "
                     f"{proof['error_margin']:.3g}, to the wheel limits "
                     f"{proof['wheel_margin']:.3g} rad/s")
    elif tube["certified_on"] == "nonlinear":  # Z holds for the slipping robot over R
        region = tube["region"]
        lines.append(f"certified on the slipping robot over e_bar in +-"
                     f"{[round(h, 5) for h in region['error_upper']]}, u_bar in +-"
                     f"{[round(h, 4) for h in region['input_upper']]}: remainder half-widths "
                     f"{[float(f'{h:.3g}') for h in tube['remainder_halfwidths']]}, terminal "
                     f"set {tube['terminal_set']['rows']} rows")
    if "envelope" in tube:  # a trajectory: the tube holds over its speed envelope
        envelope = tube["envelope"]
        lines.append(f"envelope: v_r in {[round(v, 4) for v in envelope['speed']]} m/s, "
                     f"omega_r in {[round(w, 4) for w in envelope['turn_rate']]} rad/s; worst "
                     f"facet margin at its vertices {tube['vertex_max_violation']:.3g} (<= 0: "
                     "certified there)")
    return "\n".join(lines) + "\n"


def terminal_table(content: dict[str, Any]) -> str:
    """A short fixed-width table of our controllers for the terminal."""
    header = (f"{'controller':<12} {'vars':>4} {'median us':>9} {'p99 us':>8} "
              f"{'final error [cm, cm, deg]':>27} {'violations':>10} {'tube exits':>10} "
              f"{'QP failures':>11} {'fallbacks':>9} {'max |w|':>7} {'saturated':>9} "
              f"{'recoveries':>10}")
    lines = [header]
    for name, c in content["controllers"].items():
        t = c["step_time_s"]
        final = "[" + ", ".join(f"{v:.2f}" for v in c["final_error"]) + "]"
        lines.append(
            f"{LABELS[name]:<12} {c['decision_variables']:>4} {t['median'] * 1e6:>9.1f} "
            f"{t['p99'] * 1e6:>8.1f} {final:>27} {c['violations']:>10} {c['tube_exits']:>10} "
            f"{c['qp_failures']:>11} {c['fallbacks']:>9} {c['max_wheel_speed']:>7.2f} "
            f"{c['saturated_samples']:>9} {c['recoveries']:>10}")
    if on_paper_circle(content):  # the paper's figures hold for its circle only
        paper = PAPER_TABLE_1["robust_lmpc"]
        lines.append(f"paper's robust LMPC (MATLAB, other machine): mean "
                     f"{paper['mean'] * 1e3:.0f} ms per step, final error {paper['final_error']}")
    return "\n".join(lines) + "\n"


def _csv(rows: list[dict[str, Any]]) -> str:
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=TABLE_COLUMNS, lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    return buffer.getvalue()


def write_report(experiment: ExperimentResult, out: Path) -> list[Path]:
    """Write table1.md/csv, summary.json and the four figures into ``out``; return the paths.

    Files are produced in a temporary folder inside ``out`` (``.rlmpc-*.tmp``, a short name
    whatever ``out``'s) and moved into place only when all of them exist, each by an atomic
    rename (:func:`rlmpc.files.move_into`).

    Raises:
        OutputPathError: ``out`` is not a folder that can be written, or one of the files
            exists and is not a regular file (a device node, a FIFO); checked before
            anything is written.
    """
    from .figures import draw_figures

    out = check_folder(Path(out), REPORT_FILES, "the report folder")
    out.mkdir(parents=True, exist_ok=True)
    content = summary(experiment)
    rows = table_rows(content)
    staging = Path(tempfile.mkdtemp(prefix=TEMPORARY_PREFIX, suffix=".tmp", dir=out))
    try:
        note = (f"Table 1, {experiment.config.plant} plant, {experiment.config.steps} steps, "
                f"seed {experiment.config.seed}. Step times are the controller step alone, on "
                f"{content['machine']['processor']}; the paper's rows are MATLAB on another "
                "machine.\n\n")
        (staging / "table1.md").write_text(note + markdown_table(rows))
        (staging / "table1.csv").write_text(_csv(rows))
        (staging / "summary.json").write_text(json.dumps(content, indent=2) + "\n")
        draw_figures(experiment, staging)
        written = []
        for name in REPORT_FILES:
            move_into(staging / name, out / name, "the report file")
            written.append(out / name)
        return written
    finally:
        shutil.rmtree(staging, ignore_errors=True)
