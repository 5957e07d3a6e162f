"""``rlmpc bench --embedded``: our exported step against the code generators a user would
embed instead, TinyMPC and CVXPYgen, on the host and on the emulated Cortex-M4F.

Entries, all on the recorded loop of :mod:`.replay` (the paper's 160 steps):

================== ======================================================================
rlmpc_python       our native step (one C call) from Python
rlmpc_c            our exported controller (``rlmpc export``) in its C test loop
tinympc_python     TinyMPC's Python package: ``set_x0`` + ``solve`` (standard MPC)
tinympc_c          TinyMPC's generated C++ in the same kind of C loop
cvxpygen_c         CVXPYgen's generated C (OSQP) for robust LMPC's QP, in the tube law
daqp_inside        DAQP's own solve time on robust LMPC's QPs: the floor
================== ======================================================================

On the board: instructions per step (QEMU ``-icount``; not cycles), flash and RAM of each
program, in double and float, and of an empty program (harness and replay alone). A peer
that is not installed, a compiler or emulator that is missing, or a build that fails is
an entry with ``missing``: the reason, never dropped.

TinyMPC's closed loop on the paper run (linear plant, d uniform in D, seed 0) is reported
beside ours (``tracking``): it solves the standard MPC of the same model, horizon and
limits, with no tube.
"""

from __future__ import annotations

import math
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ...control.robust import RobustLMPC
from ...errors import ParameterError
from ...model.plant import draw_disturbances
from ...model.problem import TrackingProblem, paper_problem
from ...studies.experiment import ExperimentConfig, build_controller
from . import cvxpygen_peer, ours, tinympc_peer
from .builds import Outcome
from .environments import PEERS, check_environment, find_peer
from .peer_output import quote
from .replay import Replay, record_replay

__all__ = ["EMBEDDED_DESCRIPTIONS", "QUICK_EMBEDDED", "EmbeddedConfig", "embedded_markdown",
           "run_embedded_benchmark"]

EMBEDDED_DESCRIPTIONS = {
    "rlmpc_python": "ours: robust LMPC, the native step (one C call) from Python",
    "rlmpc_c": "ours: robust LMPC exported by rlmpc export, in its C test loop",
    "tinympc_python": "TinyMPC 0.0.8 from Python (set_x0 + solve): standard MPC, no tube, "
                      "no Laguerre basis (30 inputs)",
    "tinympc_c": "TinyMPC's generated C++ (Eigen) in a C loop: standard MPC, no tube",
    "cvxpygen_c": "CVXPYgen's generated C (OSQP) for robust LMPC's QP, in the tube law",
    "daqp_inside": "floor: DAQP's own solve time on robust LMPC's QPs",
}
BOARD_TOOLS = ("rlmpc", "tinympc", "cvxpygen")


@dataclass(frozen=True)
class EmbeddedConfig:
    """What the embedded comparison measures.

    Attributes:
        c_repeats: replays of the recorded loop by each host C program.
        python_repeats: replays by each Python entry (ours, TinyMPC's, DAQP's).
        board: whether to build and run the board programs.
        precisions: the board builds.
        tinympc_venv, cvxpygen_venv: the peers' virtual environments (None: the defaults
            of :data:`~.environments.PEERS`, under the working directory).
        seed: the paper run's disturbance seed (tracking).
    """

    c_repeats: int = 100
    python_repeats: int = 20
    board: bool = True
    precisions: tuple[str, ...] = ("double", "float")
    tinympc_venv: Path | None = None
    cvxpygen_venv: Path | None = None
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("c_repeats", "python_repeats"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ParameterError(f"{name} must be an integer >= 1, got {value!r}")
        for precision in self.precisions:
            if precision not in ("double", "float"):
                raise ParameterError(
                    f"precisions must be 'double' or 'float', got {precision!r}")
        for name in ("tinympc_venv", "cvxpygen_venv"):  # before anything is measured
            if getattr(self, name) is not None:
                object.__setattr__(self, name, check_environment(getattr(self, name), name))


QUICK_EMBEDDED = EmbeddedConfig(c_repeats=2, python_repeats=2, precisions=("float",))
"""A smoke run: every entry, few repeats, the board in float only."""


def _guarded(build: Callable[[], Outcome], what: str) -> Outcome:
    """``build()``, or an Outcome with the reason when the peer's generated code is not what
    the build expects (a file missing, a declaration not found): that peer fails, not the
    benchmark."""
    try:
        return build()
    except (OSError, ValueError) as e:
        return Outcome(None, f"{what}: {quote(str(e))}")


def _host_entry(outcome: Outcome, **extra: Any) -> dict[str, Any]:
    if outcome.report is None:
        return {"missing": outcome.missing}
    report = outcome.report
    return {"median_step_s": report.median_ticks * 1e-9, "failures": report.failures,
            "worst_difference": report.worst, **extra}


def _board_entry(outcome: Outcome) -> dict[str, Any]:
    if outcome.report is None:
        return {"missing": outcome.missing}
    return {**outcome.figures, "failures": outcome.report.failures,
            "worst_difference": outcome.report.worst}


def _tracking(errors: np.ndarray, inputs: np.ndarray, problem: TrackingProblem
              ) -> dict[str, Any]:
    """Final and RMS error (cm, cm, deg; the RMS over every sample, e(0) included, as
    ``rlmpc paper``'s table) and the samples outside E or U of a closed loop."""
    scale = np.array([100.0, 100.0, 180.0 / math.pi])
    lower, upper = problem.feedback_bounds
    return {"final_error_cm_cm_deg": (errors[-1] * scale).tolist(),
            "rms_error_cm_cm_deg": (np.sqrt(np.mean(errors**2, axis=0)) * scale).tolist(),
            "error_violations": int(np.sum(np.any(np.abs(errors) > problem.error_limit + 1e-9,
                                                  axis=1))),
            "input_violations": int(np.sum(np.any((inputs < lower - 1e-9)
                                                  | (inputs > upper + 1e-9), axis=1)))}


def _our_tracking(problem: TrackingProblem, replay: Replay, seed: int) -> dict[str, Any]:
    """Robust LMPC and standard MPC on the paper run: e+ = A e + B u + d, d as TinyMPC's."""
    a, b = problem.model.matrices
    disturbances = np.asarray(draw_disturbances(problem.disturbance, replay.steps, seed))
    out = {}
    for name, controller in (("robust_lmpc", RobustLMPC(problem)),
                             ("mpc", build_controller("mpc", problem, ExperimentConfig()))):
        e = replay.e0.copy()
        controller.reset(e)
        errors, inputs = [e.copy()], []
        for d in disturbances:
            u = controller.step(e).feedback
            inputs.append(u)
            e = a @ e + b @ u + d
            errors.append(e.copy())
        out[name] = _tracking(np.array(errors), np.array(inputs), problem)
    return out


def _tinympc(config: EmbeddedConfig, problem: TrackingProblem, replay: Replay, folder: Path
             ) -> tuple[dict[str, Any], dict[str, Any], dict[str, Any]]:
    """(host entries, board entries by precision, tracking)."""
    python, reason = find_peer("tinympc", config.tinympc_venv)
    if python is None:
        missing = {"missing": reason}
        return ({"tinympc_python": missing, "tinympc_c": missing},
                {p: missing for p in config.precisions}, missing)
    job = tinympc_peer.generate_and_time(python, problem, replay, config.python_repeats,
                                         folder, config.seed)
    if job["status"] != "ok":
        why = job["status"].removeprefix("failed: ")
        missing = {"missing": f"the TinyMPC job failed: {why}"}
        return ({"tinympc_python": missing, "tinympc_c": missing},
                {p: missing for p in config.precisions}, missing)
    timing = job["replay"]
    host = {"tinympc_python": {
        "median_step_s": timing["median_s"], "failures": timing["unsolved"],
        "mean_iterations": timing["mean_iterations"],
        "max_abs_difference_from_our_mpc": timing["max_abs_difference_from_our_mpc"],
        "versions": job["versions"], "rho": tinympc_peer.RHO}}
    code = Path(job["codegen"]["dir"])
    build = "TinyMPC's generated code cannot be built"
    quiet = _guarded(lambda: tinympc_peer.run_generated(
        code, replay, folder / "host_quiet", board=False, precision="double",
        repeat=config.c_repeats), build)
    loud = _guarded(lambda: tinympc_peer.run_generated(
        code, replay, folder / "host_as_generated", board=False, precision="double",
        repeat=config.c_repeats, quiet=False), build)
    host["tinympc_c"] = _host_entry(
        quiet, max_abs_difference_from_our_mpc=quiet.report.worst if quiet.report else None,
        as_generated_median_step_s=(loud.report.median_ticks * 1e-9 if loud.report else None),
        as_generated_missing=loud.missing,
        note="the per-solve std::cout line removed from the build's copy; "
             "as_generated: with it, stdout to /dev/null")
    board = {}
    for precision in config.precisions if config.board else ():
        board[precision] = _board_entry(_guarded(lambda p=precision: tinympc_peer.run_generated(
            code, replay, folder / f"board_{p}", board=True, precision=p, repeat=1), build))
    closed = job["closed_loop"]
    tracking = _tracking(np.array(closed["errors"]), np.array(closed["inputs"]), problem)
    tracking["unsolved"] = int(len(closed["solved"]) - sum(closed["solved"]))
    return host, board, tracking


def _cvxpygen(config: EmbeddedConfig, problem: TrackingProblem, replay: Replay, folder: Path
              ) -> tuple[dict[str, Any], dict[str, Any]]:
    """(host entry, board entries by precision)."""
    python, reason = find_peer("cvxpygen", config.cvxpygen_venv)
    if python is None:
        return {"missing": reason}, {p: {"missing": reason} for p in config.precisions}
    controller = RobustLMPC(problem, native=False)
    job = cvxpygen_peer.generate(python, controller, replay, folder)
    if job["status"] != "ok":
        why = job["status"].removeprefix("failed: ")
        missing = {"missing": f"the CVXPYgen job failed: {why}"}
        return missing, {p: missing for p in config.precisions}
    code = Path(job["code_dir"])
    build = "CVXPYgen's generated code cannot be built"
    host = _guarded(lambda: cvxpygen_peer.run_generated(
        code, controller, replay, folder / "host", board=False, precision="double",
        repeat=config.c_repeats), build)
    worst = host.report.worst if host.report else None
    entry = _host_entry(
        host, generation_s=job["generation_s"], versions=job["versions"],
        cvxpy_check=job["cvxpy_check"], solver="OSQP", eps=cvxpygen_peer.OSQP_EPS,
        first_input_agreement={
            "max_abs_difference": worst, "tolerance": cvxpygen_peer.AGREEMENT_TOLERANCE,
            "agrees": None if worst is None else bool(worst <= cvxpygen_peer.AGREEMENT_TOLERANCE),
            "steps": replay.steps, "compared": "u and u_bar of the generated C inside the tube "
                                               "law against our step's"})
    board = {}
    for precision in config.precisions if config.board else ():
        board[precision] = _board_entry(_guarded(lambda p=precision: cvxpygen_peer.run_generated(
            code, controller, replay, folder / f"board_{p}", board=True, precision=p,
            repeat=1), build))
        board[precision]["eps"] = (cvxpygen_peer.OSQP_EPS_FLOAT if precision == "float"
                                   else cvxpygen_peer.OSQP_EPS)
    return entry, board


def _ratio(slow: dict[str, Any], fast: dict[str, Any], key: str) -> float | None:
    if slow.get(key) is None or fast.get(key) is None:
        return None
    return float(slow[key] / fast[key])


def _ratios(host: dict[str, Any], board: dict[str, Any]) -> dict[str, Any]:
    ours_c, ours_py = host["rlmpc_c"], host["rlmpc_python"]
    out: dict[str, Any] = {
        "tinympc_c/rlmpc_c": _ratio(host["tinympc_c"], ours_c, "median_step_s"),
        "cvxpygen_c/rlmpc_c": _ratio(host["cvxpygen_c"], ours_c, "median_step_s"),
        "tinympc_python/rlmpc_python": _ratio(host["tinympc_python"], ours_py, "median_step_s"),
        "rlmpc_c/daqp_inside": _ratio(ours_c, host["daqp_inside"], "median_step_s"),
        "board": {}}
    for precision, tools in board.get("programs", {}).items():
        mine = tools["rlmpc"]
        out["board"][precision] = {
            f"{tool}/rlmpc instructions": _ratio(tools[tool], mine,
                                                 "instructions_per_step_median")
            for tool in BOARD_TOOLS[1:]} | {
            f"{tool}/rlmpc flash": _ratio(tools[tool], mine, "flash_bytes")
            for tool in BOARD_TOOLS[1:]}
    return out


def _targets(ratios: dict[str, Any]) -> list[dict[str, Any]]:
    rows: list[tuple[str, float | None, float]] = [
        ("TinyMPC's generated step / our exported step, host", ratios["tinympc_c/rlmpc_c"], 2.0),
        ("CVXPYgen's generated step / our exported step, host", ratios["cvxpygen_c/rlmpc_c"],
         2.0)]
    for precision, figures in ratios["board"].items():
        for tool, label in (("tinympc", "TinyMPC"), ("cvxpygen", "CVXPYgen")):
            rows.append((f"{label} / ours, instructions per step, board, {precision}",
                         figures[f"{tool}/rlmpc instructions"], 2.0))
        rows.append((f"TinyMPC's flash / ours, board, {precision}",
                     figures["tinympc/rlmpc flash"], 1.0))
    out = []
    for what, value, bound in rows:
        # flash: ours must be smaller (ratio > 1); the steps: at least 2x faster
        met = None if value is None else (value > bound if bound == 1.0 else value >= bound)
        out.append({"target": what, "measured": value,
                    "bound": f"> {bound:g}" if bound == 1.0 else f">= {bound:g}", "met": met})
    return out


def run_embedded_benchmark(config: EmbeddedConfig | None = None) -> dict[str, Any]:
    """Measure the embedded comparison; the ``embedded`` content of ``bench.json``."""
    config = EmbeddedConfig() if config is None else config
    problem = paper_problem()
    replay = record_replay(problem)
    with tempfile.TemporaryDirectory(prefix="rlmpc-embedded-") as tmp:
        folder = Path(tmp)
        host: dict[str, Any] = {
            "rlmpc_python": ours.native_step_from_python(problem, replay,
                                                         config.python_repeats),
            "rlmpc_c": _host_entry(ours.exported_controller(
                problem, folder / "ours_host", board=False, precision="double",
                repeats=config.c_repeats)),
            "daqp_inside": ours.daqp_floor(problem, replay, config.python_repeats),
        }
        tiny_host, tiny_board, tiny_tracking = _tinympc(config, problem, replay,
                                                        folder / "tinympc")
        host.update(tiny_host)
        host["cvxpygen_c"], cvx_board = _cvxpygen(config, problem, replay, folder / "cvxpygen")
        programs: dict[str, dict[str, Any]] = {}
        for precision in config.precisions if config.board else ():
            programs[precision] = {
                "rlmpc": _board_entry(ours.exported_controller(
                    problem, folder / f"ours_board_{precision}", board=True,
                    precision=precision, repeats=1)),
                "tinympc": tiny_board[precision], "cvxpygen": cvx_board[precision]}
        empty = (_board_entry(ours.empty_board_program(replay, folder / "empty"))
                 if config.board else {"missing": "the board was not asked for"})
    for name, entry in host.items():
        entry["description"] = EMBEDDED_DESCRIPTIONS[name]
    board = {"programs": programs, "empty_program": empty,
             "note": "instructions are QEMU -icount counts (mps2-an386), not Cortex-M4 "
                     "cycles; flash = text + data, RAM = data + bss of the whole program "
                     "(controller, solver, the 160-step replay and the harness), the fixed "
                     "32 kB heap and stack not included (TinyMPC's Eigen matrices live on "
                     "that heap)"}
    tracking = {**_our_tracking(problem, replay, config.seed), "tinympc": tiny_tracking,
                "run": f"the paper run: linear plant, d uniform in D (seed {config.seed}), "
                       f"{replay.steps} steps from e(0) = {replay.e0.tolist()}"}
    ratios = _ratios(host, board)
    return {"config": {"c_repeats": config.c_repeats, "python_repeats": config.python_repeats,
                       "board": config.board, "precisions": list(config.precisions),
                       "seed": config.seed},
            "environments": {name: peer.requirement for name, peer in PEERS.items()},
            "replay": {"steps": replay.steps, "note": "the exported controller's own timing "
                       "loop: paper's robust LMPC on its linear model, d at the vertices of D"},
            "host": host, "board": board, "tracking": tracking, "ratios": ratios,
            "targets": _targets(ratios)}


# ------------------------------------------------------------------------------ output

def _us(entry: dict[str, Any], key: str = "median_step_s") -> str:
    value = entry.get(key)
    return "missing" if value is None else f"{1e6 * value:,.2f}"


def embedded_markdown(content: dict[str, Any]) -> str:
    """The ``## Embedded`` section of bench.md."""
    host, board = content["host"], content["board"]
    lines = ["## Embedded: against TinyMPC and CVXPYgen", "",
             "| entry | problem | median step (us) | note |", "|---|---|---|---|"]
    problems = {"rlmpc_python": "robust LMPC, 4 variables", "rlmpc_c": "robust LMPC, 4 variables",
                "tinympc_python": "standard MPC, 30 inputs", "tinympc_c": "standard MPC, 30 inputs",
                "cvxpygen_c": "robust LMPC QP, 4 variables", "daqp_inside": "robust LMPC QP"}
    for name, entry in host.items():
        note = entry.get("missing") or entry["description"]
        lines.append(f"| {name} | {problems[name]} | {_us(entry)} | {note} |")
    agreement = host["cvxpygen_c"].get("first_input_agreement")
    if agreement:
        lines += ["", (f"CVXPYgen's u and u_bar vs ours: max {agreement['max_abs_difference']:.2e} "
                      f"rad/s over {agreement['steps']} steps "
                      f"({'agrees' if agreement['agrees'] else 'DOES NOT agree'} to 1e-6).")]
    if "max_abs_difference_from_our_mpc" in host["tinympc_python"]:
        lines += ["", ("TinyMPC's first input vs our standard MPC's: max "
                      f"{host['tinympc_python']['max_abs_difference_from_our_mpc']:.3g} rad/s "
                      "(not the same problem: its terminal weight follows from rho).")]
    lines += ["", ("| board program | precision | instructions per step (median) | flash (B) "
                  "| RAM (B) |"), "|---|---|---|---|---|"]
    for precision, tools in board["programs"].items():
        for tool, entry in tools.items():
            if "missing" in entry:
                lines.append(f"| {tool} | {precision} | missing: {entry['missing']} | | |")
            else:
                lines.append(f"| {tool} | {precision} | "
                             f"{entry['instructions_per_step_median']:,.0f} | "
                             f"{entry['flash_bytes']:,} | {entry['ram_bytes']:,} |")
    empty = board["empty_program"]
    if "flash_bytes" in empty:
        lines.append(f"| empty program (harness + replay) | | | {empty['flash_bytes']:,} | "
                     f"{empty['ram_bytes']:,} |")
    lines += ["", board["note"] + ".", "", ("| closed loop, paper run | final error [cm, cm, deg] "
              "| RMS error [cm, cm, deg] | violations (E, U) |"), "|---|---|---|---|"]
    for name, row in content["tracking"].items():
        if name == "run":
            continue
        if "missing" in row:
            lines.append(f"| {name} | missing: {row['missing']} | | |")
            continue
        final = ", ".join(f"{v:.2f}" for v in row["final_error_cm_cm_deg"])
        rms = ", ".join(f"{v:.2f}" for v in row["rms_error_cm_cm_deg"])
        lines.append(f"| {name} | [{final}] | [{rms}] | {row['error_violations']}, "
                     f"{row['input_violations']} |")
    lines += ["", "| target | measured | bound | met |", "|---|---|---|---|"]
    for t in content["targets"]:
        value = "-" if t["measured"] is None else f"{t['measured']:,.2f}"
        lines.append(f"| {t['target']} | {value} | {t['bound']} | "
                     f"{'-' if t['met'] is None else ('yes' if t['met'] else 'NO')} |")
    return "\n".join(lines) + "\n"
