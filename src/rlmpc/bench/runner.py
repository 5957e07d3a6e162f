"""Benchmark: the controller step against the paper, the bare solver and the tools a user
would pick instead, measured side by side in one run.

What is timed is the controller step alone: measured error in, wheel command out
(``controller.step``); the plant, the recording and the bookkeeping below are not. Every
entry runs its own closed loop on the linear plant (Eq. 8) with the same seeded disturbance
sequences, in *episodes* that restart from the scenario's initial error:

======== ================================================================================
paper    the paper's circle and initial error (-0.10 m, -0.20 m, -0.20 rad); episodes of
         160 steps (one lap each)
stress   wheel limits tightened to +-17 rad/s (the feedforward is about 14.2) and initial
         errors at 90 % of the tightened error box, alternating in sign; episodes of 40
         steps, so that constraints are active on a good share of steps
figure_  the paper's problem on a figure-eight (lemniscate 6 m wide, one lap in 60 s at
eight    Ts = 0.2 s: 300 samples) from the paper's initial error; episodes of one lap, each
         from a reset (the reference ends there). The prediction, the QP window, the
         feedforward and the plant follow the sample; the tube is the envelope's
======== ================================================================================

On ``figure_eight`` the only peer is CVXPY solving the same QP windows
(:class:`~rlmpc.bench.peers.CvxpyTimeVaryingRobustLMPC`): the qpsolvers peer and do-mpc's NMPC
predict with a circle's constant model and feedforward. The floor there also passes each
sample's H and C to DAQP (as our time-varying QP does when its window moves).

Entries are run interleaved, a block of steps each in turn, so that a change in the load
of a shared machine affects them alike; ratios are taken within the run.

The floor is DAQP alone on the same sequence of QPs as robust LMPC: ``daqp_call`` is the
Python call ``update`` + ``solve`` on a ``daqp.Model`` set up like ours, and
``daqp_inside`` the time DAQP reports for itself, which leaves out DAQP's update of its
least-distance problem to the new f and bounds (``daqp_update_ldp``); ``floor_c``
(:mod:`rlmpc.bench.floor`) times that update + the solve in a C loop, the floor the exported
C step is compared with; ``exported_stress`` (:mod:`rlmpc.bench.exported_pair`) times the
exported LMPC and the exported standard MPC on ``stress``, each in its C loop, and
``exported_stress_robust`` the exported robust LMPC on the stress loop whose QPs
``floor_c_stress`` replays DAQP alone on. The QP data of a block of floor calls is
prepared first, untimed, and the calls then run back to back (warm caches), so the floor
is a lower bound and ``ours / floor`` does not flatter us.
"""

from __future__ import annotations

import importlib.metadata
import os
import platform
from collections.abc import Callable
from typing import Any

from ..affine import NATIVE
from .campaigns import CampaignsConfig, run_campaigns
from .config import QUICK, BenchConfig
from .design import design_times, envelope_design_times
from .entries import DESCRIPTIONS, FLOOR, OURS, PEERS, TRAJECTORY_PEERS
from .exported import exported_step
from .exported_pair import exported_pair, exported_replay
from .floor import c_floor
from .measurement import measure_scenario
from .report import markdown, write_benchmark, write_embedded
from .scenarios import BenchScenario, bench_scenarios, figure_eight_problem
from .targets import targets
from .throughput import throughput

__all__ = [
    "BenchConfig",
    "BenchScenario",
    "DESCRIPTIONS",
    "FLOOR",
    "OURS",
    "PEERS",
    "QUICK",
    "TRAJECTORY_PEERS",
    "bench_scenarios",
    "figure_eight_problem",
    "markdown",
    "run_benchmark",
    "run_embedded",
    "total_progress",
    "write_benchmark",
    "write_embedded",
]


def _versions() -> dict[str, str | None]:
    names = ("numpy", "scipy", "daqp", "cvxpy", "osqp", "clarabel", "qpsolvers", "quadprog",
             "do-mpc", "casadi", "threadpoolctl")
    out: dict[str, str | None] = {"rlmpc": importlib.metadata.version("rlmpc")}
    for name in names:
        try:
            out[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            out[name] = None
    return out


def _machine() -> dict[str, Any]:
    from ..studies.report import _cpu_model

    return {"processor": _cpu_model(), "cores": os.cpu_count(), "platform": platform.platform(),
            "python": platform.python_version(), "native_kernels": NATIVE}


def _single_threaded_blas() -> Any:
    """BLAS limited to one thread if threadpoolctl is there (tiny products gain nothing
    from threads, and their wake-ups add jitter); else a no-op context."""
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:
        import contextlib

        return contextlib.nullcontext()
    return threadpool_limits(limits=1)


def run_benchmark(config: BenchConfig | None = None,
                  progress: Callable[[int], None] | None = None,
                  campaigns: CampaignsConfig | None = None) -> dict[str, Any]:
    """Measure everything; return the content of ``bench.json``. With ``campaigns``, also
    the campaigns of :mod:`rlmpc.bench.campaigns`, after the rest (``campaigns``)."""
    config = BenchConfig() if config is None else config
    report = (lambda _: None) if progress is None else progress
    scenarios = bench_scenarios()
    with _single_threaded_blas():
        content: dict[str, Any] = {
            "config": {name: getattr(config, name) for name in config.__dataclass_fields__},
            "machine": _machine(),
            "versions": _versions(),
            "scenarios": {name: measure_scenario(s, config, report)
                          for name, s in scenarios.items()},
            "design": design_times(scenarios["paper"].problem, config.design_repeats),
            "design_figure_eight": envelope_design_times(scenarios["figure_eight"].problem,
                                                          config.design_repeats),
            "simulation": throughput(scenarios["paper"].problem, config.simulation_steps,
                                      config.seed),
            "exported": exported_step(scenarios["paper"].problem, config.export_repeats),
            # the exported LMPC against the exported standard MPC, side by side
            "exported_stress": exported_pair(scenarios["stress"], config.export_repeats,
                                             config.seed),
            # the exported step's own statistic, on the paper's QPs: the honest floor
            "floor_c": c_floor(scenarios["paper"], 160, config.export_repeats, config.seed),
            # the same on stress: the exported robust LMPC replaying the loop whose QPs the
            # floor replays DAQP alone on
            "exported_stress_robust": exported_replay("robust_lmpc", scenarios["stress"],
                                                      config.export_repeats, config.seed),
            "floor_c_stress": c_floor(scenarios["stress"], 4 * scenarios["stress"].episode_steps,
                                      config.export_repeats, config.seed),
        }
        if campaigns is not None:
            content["campaigns"] = run_campaigns(campaigns)
    content["targets"] = targets(content)
    return content


def total_progress(config: BenchConfig) -> int:
    """Timed steps :func:`run_benchmark` reports to ``progress`` (for a progress bar)."""
    ours = (len(OURS) + 1) * config.steps  # and the floor
    peers = (2 * len(PEERS) + len(TRAJECTORY_PEERS)) * config.peer_steps if config.peers else 0
    return 3 * ours + peers


def run_embedded(config: Any = None) -> dict[str, Any]:
    """``rlmpc bench --embedded``: the machine, the versions and
    :func:`~rlmpc.bench.embedded.benchmark.run_embedded_benchmark`'s figures."""
    from .embedded.benchmark import run_embedded_benchmark

    with _single_threaded_blas():
        embedded = run_embedded_benchmark(config)
    return {"machine": _machine(), "versions": _versions(), "embedded": embedded}
