"""One scenario measured: every entry's loop run interleaved, block by block, their
statistics and ratios, and the peers' first-input agreement with ours."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from .._checks import FloatArray
from ..control.robust import RobustLMPC
from .config import BenchConfig
from .entries import DESCRIPTIONS, PEERS, our_controllers, peer_controllers
from .loops import DaqpFloor, Loop, active_share, run_controller
from .scenarios import PAPER_STEP_TIME, BenchScenario

__all__ = [
    "AGREEMENT_TOLERANCE",
    "first_input_agreements",
    "measure_scenario",
    "scenario_ratios",
    "statistics",
]

AGREEMENT_TOLERANCE = 1e-6  # rad/s, first input of a peer solving the same QP


def first_input_agreements(scenario: BenchScenario, peers: dict[str, Any], steps: int
                           ) -> dict[str, Any]:
    """Max |u_ours - u_peer| (and u_bar) over a closed loop of ours, for the peers that solve
    the same QP."""
    from .peers import first_input_agreement

    recorder = Loop("record", RobustLMPC(scenario.problem), scenario, 10_000, None)
    episodes: list[list[FloatArray]] = []
    for _ in range(steps):
        e = recorder.error().copy()  # starts a new episode when the last one is over
        if recorder.k == 0:
            episodes.append([])
        episodes[-1].append(e)
        recorder.advance(recorder.controller.step(e))
    out: dict[str, Any] = {}
    for name, peer in peers.items():
        if name == "do_mpc_nmpc":
            out[name] = {"same_problem": False, "max_abs_difference": None,
                         "note": "nonlinear MPC of the robot: not the same problem"}
            continue
        # The peers implement the plain tube law (no re-anchoring, no command guard): both
        # are reset at each episode's start, as the recording was.
        worst = max(first_input_agreement(RobustLMPC(scenario.problem, recovery=False), peer,
                                          episode) for episode in episodes)
        out[name] = {"same_problem": True, "max_abs_difference": worst,
                     "tolerance": AGREEMENT_TOLERANCE, "agrees": worst <= AGREEMENT_TOLERANCE,
                     "steps": steps}
    return out


def statistics(loop: Loop, variables: int, use_inside: bool = False) -> dict[str, Any]:
    times = np.asarray(loop.inside if use_inside else loop.times, dtype=np.float64)
    median = float(np.median(times))
    iterations = [i for i in loop.iterations if i >= 0]
    inside = np.asarray(loop.inside, dtype=np.float64)
    inside = inside[np.isfinite(inside)]
    return {
        "decision_variables": variables,
        "steps": int(times.size),
        "median_s": median,
        "p99_s": float(np.percentile(times, 99)),
        "max_s": float(np.max(times)),
        "mean_s": float(np.mean(times)),
        # the 0th .. 100th percentiles: the distribution the figures draw
        "quantiles_s": [float(v) for v in np.percentile(times, np.arange(101))],
        "outliers_over_10x_median": int(np.sum(times > 10.0 * median)),
        "solver_reported_median_s": float(np.median(inside)) if inside.size else None,
        "mean_qp_iterations": float(np.mean(iterations)) if iterations else None,
        "active_set_share": active_share(loop),
        "solver_failures": loop.failures,
    }


def measure_scenario(scenario: BenchScenario, config: BenchConfig,
                    progress: Callable[[int], None]) -> dict[str, Any]:
    seed = config.seed
    loops = {name: Loop(name, c, scenario, seed, c.qp)
             for name, c in our_controllers(scenario.problem).items()}
    floor = DaqpFloor(scenario, seed)
    peers = peer_controllers(scenario.problem) if config.peers else {}
    for name, peer in peers.items():
        qp = peer.design.qp if hasattr(peer, "design") else None
        loops[name] = Loop(name, peer, scenario, seed, qp)

    for loop in loops.values():
        run_controller(loop, config.warm_up, timed=False)
    floor.run(config.warm_up, timed=False)
    # Interleaved rounds: every entry runs `block` steps in turn until it has its count.
    while True:
        busy = False
        for name, loop in loops.items():
            target = config.peer_steps if name in PEERS else config.steps
            count = min(config.block, target - len(loop.times))
            if count > 0:
                busy = True
                run_controller(loop, count, timed=True)
                progress(count)
        count = min(config.block, config.steps - len(floor.call.times))
        if count > 0:
            busy = True
            floor.run(count, timed=True)
            progress(count)
        if not busy:
            break

    entries = {name: statistics(loop, loop.controller.decision_variables)
               for name, loop in loops.items()}
    entries["daqp_call"] = statistics(floor.call, floor.qp.size)
    entries["daqp_inside"] = statistics(floor.call, floor.qp.size, use_inside=True)
    for name, entry in entries.items():
        entry["description"] = DESCRIPTIONS[name]
    result: dict[str, Any] = {"description": scenario.description, "entries": entries,
                              "ratios": scenario_ratios(entries)}
    if peers:
        result["first_input_agreement"] = first_input_agreements(scenario, peers,
                                                                 config.agreement_steps)
        cvxpy = peers["cvxpy_robust_lmpc"]
        result["cvxpy_solver"] = getattr(cvxpy, "solver_name", None)
    return result


def scenario_ratios(entries: dict[str, Any]) -> dict[str, Any]:
    """Median step-time ratios within the run; ``>1`` means the first is slower."""
    def ratio(slow: str, fast: str) -> float | None:
        if slow not in entries or fast not in entries:
            return None
        return entries[slow]["median_s"] / entries[fast]["median_s"]

    ours = entries["robust_lmpc"]["median_s"]
    return {
        "peer_over_ours": {peer: ratio(peer, "robust_lmpc") for peer in PEERS
                           if peer in entries},
        "ours_over_floor": {"robust_lmpc/daqp_call": ratio("robust_lmpc", "daqp_call"),
                            "robust_lmpc/daqp_inside": ratio("robust_lmpc", "daqp_inside"),
                            "lmpc/daqp_call": ratio("lmpc", "daqp_call")},
        "mpc_over_lmpc": ratio("mpc", "lmpc"),
        "mpc_over_lmpc_inside_solver": (
            entries["mpc"]["solver_reported_median_s"] / entries["lmpc"]["solver_reported_median_s"]),
        "tube_mpc_over_robust_lmpc": ratio("tube_mpc", "robust_lmpc"),
        "python_over_native": {"robust_lmpc": ratio("robust_lmpc_python", "robust_lmpc"),
                               "lmpc": ratio("lmpc_python", "lmpc")},
        "estimating_over_robust_lmpc": ratio("robust_lmpc_estimating", "robust_lmpc"),
        "paper_over_ours": {"value": PAPER_STEP_TIME / ours, "cross_machine": True,
                            "note": "the paper's 0.052 s is MATLAB + MPT3 on another machine"},
    }
