"""``bench.md`` and the writing of ``bench.json``, ``bench.md`` and the figures
(:mod:`rlmpc.bench.plots`) for the whole benchmark, and of ``bench.json`` and ``bench.md`` for
``--embedded``."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

from ..files import check_folder, create_temporary, move_into
from .campaigns_report import campaigns_markdown
from .entries import PEERS
from .plots import PLOT_FILES, plot_writers

__all__ = ["EMBEDDED_FILES", "OUTPUT_FILES", "check_output", "markdown", "measured_text",
           "write_benchmark", "write_embedded"]

EMBEDDED_FILES = ("bench.json", "bench.md")  # rlmpc bench --embedded
OUTPUT_FILES = (*EMBEDDED_FILES, *PLOT_FILES)


def _us(seconds: float) -> str:
    return f"{1e6 * seconds:,.1f}"


def measured_text(value: float | None) -> str:
    """A target's measured value as the tables show it (a tiny one in exponent form)."""
    if value is None:
        return "-"
    return f"{value:,.2f}" if value == 0 or abs(value) >= 0.01 else f"{value:.2e}"


def markdown(content: dict[str, Any]) -> str:
    """bench.md: the tables of ``content``."""
    machine = content["machine"]
    lines = [
        "# rlmpc benchmark", "",
        (f"Machine: {machine['processor']}, {machine['cores']} cores, Python "
        f"{machine['python']}; C kernels: {'yes' if machine['native_kernels'] else 'no'}. "
        "Step times are the controller step alone (error in, wheel command out), in "
        "microseconds; ratios are within this run."), "",
    ]
    for name, scenario in content["scenarios"].items():
        lines += [f"## Scenario `{name}`: {scenario['description']}", "",
                  ("| controller | variables | median | p99 | max | mean | inside solver "
                  "(median) | mean QP iter. | active share | median / ours |"),
                  "|---|---|---|---|---|---|---|---|---|---|"]
        ours = scenario["entries"]["robust_lmpc"]["median_s"]
        for entry_name, e in scenario["entries"].items():
            iterations = "-" if e["mean_qp_iterations"] is None else f"{e['mean_qp_iterations']:.2f}"
            share = "-" if e["active_set_share"] is None else f"{100 * e['active_set_share']:.0f} %"
            inside = ("-" if e["solver_reported_median_s"] is None
                      else _us(e["solver_reported_median_s"]))
            lines.append(f"| {entry_name} | {e['decision_variables']} | {_us(e['median_s'])} | "
                         f"{_us(e['p99_s'])} | {_us(e['max_s'])} | {_us(e['mean_s'])} | "
                         f"{inside} | {iterations} | {share} | {e['median_s'] / ours:,.2f} |")
        agreement = scenario.get("first_input_agreement", {})
        for peer, a in agreement.items():
            if a["same_problem"]:
                lines.append(f"\nFirst input of {peer} vs ours: max |du| = "
                             f"{a['max_abs_difference']:.2e} rad/s over {a['steps']} steps "
                             f"({'agrees' if a['agrees'] else 'DOES NOT agree'} to 1e-6).")
        missing = [peer for peer in PEERS if agreement and peer not in scenario["entries"]]
        if missing:
            lines.append(f"\nNot run here: {', '.join(missing)} (they predict with a constant "
                         "model and feedforward; only CVXPY solves the time-varying windows).")
        paper_ratio = scenario["ratios"]["paper_over_ours"]["value"]
        lines += ["", f"Paper's 0.052 s / our median: {paper_ratio:,.0f}x (cross-machine).", ""]
    design, simulation = content["design"], content["simulation"]
    eight = content["design_figure_eight"]
    lines += ["## Offline design and closed-loop throughput", "",
              (f"- design (K, Z with its certificate, tightening, condensing): "
              f"{design['total_ms']:.2f} ms, {design['total_python_step_ms']:.2f} ms without "
              f"the C step's set-up; with the exhaustive facet check of Z: "
              f"{design['total_with_facet_verification_ms']:.2f} ms"),
              _design_parts(design),
              (f"- figure_eight ({eight['windows']} samples, envelope v in "
              f"[{eight['envelope']['speed'][0]:.3f}, {eight['envelope']['speed'][1]:.3f}] m/s, "
              f"omega in [{eight['envelope']['turn_rate'][0]:.3f}, "
              f"{eight['envelope']['turn_rate'][1]:.3f}] rad/s): envelope tube design "
              f"{eight['envelope_tube_ms']:.2f} ms, one window condensed in Python "
              f"{eight['window_condensing_us']:.0f} us; the whole RobustLMPC construction "
              f"{eight['controller_ms']:.2f} ms"),
              (f"- closed-loop robust LMPC on the linear plant, plant and recording included: "
              f"{simulation['steps_per_s_median']:,.0f} steps/s with the tube gauge of every "
              f"sample, {simulation['steps_per_s_median_without_tube_gauge']:,.0f} steps/s "
              f"without (median of 3 runs of {simulation['steps']} steps)"), "",
              *_exported_lines(content)]
    if "campaigns" in content:  # rlmpc bench --campaigns
        lines += campaigns_markdown(content["campaigns"])
    lines += ["## Targets", "", "| target | measured | bound | met |", "|---|---|---|---|"]
    for t in content["targets"]:
        lines.append(f"| {t['target']} | {measured_text(t['measured'])} | {t['bound']} | "
                     f"{'-' if t['met'] is None else ('yes' if t['met'] else 'NO')} |")
    versions = ", ".join(f"{k} {v}" for k, v in content["versions"].items() if v)
    lines += ["", f"Versions: {versions}.", ""]
    return "\n".join(lines)


def _exported_lines(content: dict[str, Any]) -> list[str]:
    """bench.md's exported steps in their C loops: the paper's robust LMPC, and LMPC beside
    standard MPC on ``stress`` (:mod:`rlmpc.bench.exported_pair`); a missing one with why."""
    exported, pair = content["exported"], content["exported_stress"]
    lines = ["## Exported C step in a C loop", ""]
    lines.append(f"- paper, robust LMPC: median {1e6 * exported['median_step_s']:.2f} us"
                 if "median_step_s" in exported
                 else f"- paper: not measured ({exported['missing']})")
    if "mpc_over_lmpc" in pair:
        lines.append(f"- stress: LMPC {1e6 * pair['lmpc_median_step_s']:.2f} us, standard "
                     f"MPC {1e6 * pair['mpc_median_step_s']:.2f} us, standard MPC / LMPC "
                     f"{pair['mpc_over_lmpc']:.2f} (commands within "
                     f"{max(pair['lmpc_worst_difference'], pair['mpc_worst_difference']):.1e} "
                     "rad/s of the Python steps)")
    else:
        lines.append(f"- stress: not measured ({pair['missing']})")
    robust, floor = content["exported_stress_robust"], content["floor_c_stress"]
    if "median_step_s" in robust and "update_solve_s" in floor:
        lines.append(f"- stress, robust LMPC: median {1e6 * robust['median_step_s']:.2f} us "
                     f"against DAQP's update + solve of the same QPs in a C loop "
                     f"{1e6 * floor['update_solve_s']:.2f} us")
    else:
        lines.append("- stress, robust LMPC against the floor: not measured "
                     f"({robust.get('missing') or floor.get('missing')})")
    return [*lines, ""]


_DESIGN_PARTS = (("lqr_ms", "LQR (DARE and its checks)"), ("tube_ms", "tube"),
                 ("mrpi_ms", "of which the mRPI"), ("condensing_ms", "one condensed QP"),
                 ("followers_ms", "the 4 QPs of the plan followers"),
                 ("gauge_directions_ms", "Z's gauge directions"),
                 ("facet_normals_ms", "of which Z's facet normals"),
                 ("membership_ms", "tube membership"),
                 ("design_value_ms", "design value (with Z's gauge directions)"),
                 ("native_build_ms", "C step set-up"))


def _design_parts(design: dict[str, Any]) -> str:
    """The design's parts, each timed alone (ms), the ones a bench.json has."""
    parts = [f"{what} {design[key]:.2f}" for key, what in _DESIGN_PARTS if key in design]
    return "  - parts, each timed alone (ms): " + ", ".join(parts)


def write_benchmark(content: dict[str, Any], out: Path) -> list[Path]:
    """Write bench.json, bench.md and the figures (:mod:`rlmpc.bench.plots`) into ``out``:
    every file is written to a temporary one first, and all are renamed into place only
    when all exist."""
    return _write_files({"bench.json": json.dumps(content, indent=2) + "\n",
                         "bench.md": markdown(content)}, Path(out), plot_writers(content))


def write_embedded(content: dict[str, Any], out: Path) -> list[Path]:
    """Write :func:`run_embedded`'s content as bench.json and bench.md into ``out``."""
    from .embedded.benchmark import embedded_markdown

    machine = content["machine"]
    versions = ", ".join(f"{k} {v}" for k, v in content["versions"].items() if v)
    text = "\n".join([
        "# rlmpc benchmark: embedded", "",
        (f"Machine: {machine['processor']}, {machine['cores']} cores, Python "
         f"{machine['python']}. Step times in microseconds, the median over the 160 steps of "
         "each step's fastest repeat; ratios are within this run."), "",
        embedded_markdown(content["embedded"]), f"Versions: {versions}.", ""])
    return _write_files({"bench.json": json.dumps(content, indent=2) + "\n",
                         "bench.md": text}, Path(out))


def check_output(out: Path, embedded: bool = False) -> Path:
    """``out`` if the benchmark's files can be written into it (:data:`OUTPUT_FILES`, or
    with ``embedded`` bench.json and bench.md alone; :func:`rlmpc.files.check_folder`: a
    writable folder or one that can be made, and each file new or a regular one); called
    before anything is measured.

    Raises:
        OutputPathError: naming ``--out`` and the fix.
    """
    return check_folder(Path(out), EMBEDDED_FILES if embedded else OUTPUT_FILES, "--out")


def _write_files(texts: dict[str, str], out: Path,
                 drawings: dict[str, Callable[[Path], None]] | None = None) -> list[Path]:
    """Write ``texts`` (file name -> text) and ``drawings`` (file name -> a function that
    draws the file at a given path) into ``out``, each to a temporary file first
    (``.rlmpc-*.tmp``), moved into place only when all exist; a file that is not a regular
    one is refused before anything is written (:mod:`rlmpc.files`)."""
    drawings = {} if drawings is None else drawings
    out = check_folder(out, [*texts, *drawings], "--out")
    out.mkdir(parents=True, exist_ok=True)
    staged: dict[str, str] = {}
    try:
        for name, text in texts.items():
            staged[name] = str(create_temporary(out))
            Path(staged[name]).write_text(text, encoding="utf-8")
        for name, draw in drawings.items():
            staged[name] = str(create_temporary(out))
            draw(Path(staged[name]))
        for name, temporary in staged.items():
            move_into(Path(temporary), out / name, "--out")
        return [out / name for name in staged]
    finally:
        for temporary in staged.values():
            Path(temporary).unlink(missing_ok=True)
