"""``rlmpc bench --campaigns``: the campaigns' figures, measured after the step times.

- the figure-eight's Monte Carlo campaign on the linear time-varying model,
  ``rlmpc montecarlo figure_eight_linear.toml --runs R --controllers robust_lmpc`` (the
  scenario the package ships, equal to ``examples/figure_eight_linear.toml``), run as the
  command itself in a subprocess and timed whole (interpreter start, design, runs and the
  files it writes, into a temporary folder removed afterwards): wall-clock seconds, CPU
  seconds (the command's and its worker processes', ``RUSAGE_CHILDREN``) and the counts of
  its ``summary.json``;
- every figure of that campaign's first runs with the C step against the Python step
  (:func:`rlmpc.bench.montecarlo_agreement.agreement`, in this process);
- the certified campaigns on the exact slipping robot per adversary
  (:func:`rlmpc.bench.slip_campaigns.certified_campaigns`, in this process): the circle, the
  eight's 200-sample runs and its whole laps, the designs' seconds apart from the runs'.
"""

from __future__ import annotations

import json
import resource
import subprocess
import sys
import tempfile
import time
from dataclasses import asdict, dataclass, replace
from importlib import resources
from pathlib import Path
from typing import Any

from ..control.native import NATIVE_STEP
from ..errors import CampaignError, DependencyError, ParameterError
from ..limits import MAX_RUNS
from ..studies.campaign_spec import CampaignSpec
from ..studies.scenario import load_scenario
from .montecarlo_agreement import agreement
from .slip_campaigns import certified_campaigns

__all__ = ["MONTECARLO_SCENARIO", "QUICK_CAMPAIGNS", "CampaignsConfig", "campaigns_config",
           "run_campaigns", "time_montecarlo"]

MONTECARLO_SCENARIO = "figure_eight_linear.toml"  # in rlmpc/scenarios
CONTROLLER = "robust_lmpc"


@dataclass(frozen=True)
class CampaignsConfig:
    """How many runs each campaign has.

    Attributes:
        montecarlo_runs: runs of the figure-eight's Monte Carlo command.
        agreement_runs: its first runs compared between the C and the Python step.
        circle_runs: certified circle runs (160 steps) per adversary.
        eight_runs: certified eight runs per adversary, of ``eight_steps`` samples.
        eight_steps: samples of each of those runs.
        lap_runs: whole-lap runs (9,600 samples) of the certified eight per adversary; 0
            leaves them out.
        seed: the seed of every campaign.
    """

    montecarlo_runs: int = 10_000
    agreement_runs: int = 200
    circle_runs: int = 1000
    eight_runs: int = 1000
    eight_steps: int = 200
    lap_runs: int = 100
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("montecarlo_runs", "agreement_runs", "circle_runs", "eight_runs",
                     "eight_steps", "lap_runs", "seed"):
            value, low = getattr(self, name), 0 if name in ("lap_runs", "seed") else 1
            if isinstance(value, bool) or not isinstance(value, int) or value < low:
                raise ParameterError(f"{name} must be an integer >= {low}, got {value!r}")
        if self.agreement_runs > self.montecarlo_runs:
            raise ParameterError(f"agreement_runs ({self.agreement_runs}) must be at most "
                                 f"montecarlo_runs ({self.montecarlo_runs}): they are its "
                                 "first runs")


QUICK_CAMPAIGNS = CampaignsConfig(montecarlo_runs=4, agreement_runs=2, circle_runs=2,
                                  eight_runs=2, eight_steps=10, lap_runs=1)
"""A smoke run: every campaign and figure, a few runs (times not meaningful)."""


def campaigns_config(quick: bool, lap_runs: int | None, seed: int) -> CampaignsConfig:
    """``rlmpc bench --campaigns``'s runs (``--quick``: :data:`QUICK_CAMPAIGNS`), with
    ``--lap-runs`` (None: the default) and ``--seed``; called before anything is measured.

    Raises:
        ParameterError: ``lap_runs`` below 0 or above ``MAX_RUNS``, named as ``--lap-runs``.
        DependencyError: the C step is not built (the campaigns compare it with the Python
            step, and the certified campaigns' runs are in C).
    """
    if lap_runs is not None and not 0 <= lap_runs <= MAX_RUNS:
        raise ParameterError(f"--lap-runs must be an integer in [0, {MAX_RUNS:,}] (0: no whole "
                             f"laps), got {lap_runs}")
    if not NATIVE_STEP:
        raise DependencyError("--campaigns needs the C step: build it with `python setup.py "
                              "build_ext --inplace` (or install rlmpc from its wheel)")
    config = QUICK_CAMPAIGNS if quick else CampaignsConfig()
    return replace(config, seed=seed, lap_runs=config.lap_runs if lap_runs is None else lap_runs)


def _children_cpu_s() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def time_montecarlo(scenario: Path, runs: int, seed: int) -> dict[str, Any]:
    """The Monte Carlo command run whole in a subprocess (module docstring).

    Raises:
        CampaignError: the command failed; the message ends with its error output's tail.
    """
    with tempfile.TemporaryDirectory(prefix="rlmpc-bench-montecarlo-") as folder:
        out = Path(folder) / "campaign"
        arguments = ["montecarlo", str(scenario), "--runs", str(runs), "--controllers",
                     CONTROLLER, "--seed", str(seed), "--out", str(out)]
        cpu, tic = _children_cpu_s(), time.perf_counter()
        done = subprocess.run([sys.executable, "-m", "rlmpc", *arguments],
                              capture_output=True, text=True, check=False)
        wall, cpu = time.perf_counter() - tic, _children_cpu_s() - cpu
        if done.returncode != 0:
            tail = (done.stderr or done.stdout).strip().splitlines()[-5:]
            raise CampaignError(f"rlmpc {' '.join(arguments[:-2])} exited with "
                                f"{done.returncode}: {' / '.join(tail)}")
        content = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    controller = content["controllers"][CONTROLLER]
    totals = controller["totals"]
    return {"command": f"rlmpc montecarlo {MONTECARLO_SCENARIO} --runs {runs} --controllers "
                       f"{CONTROLLER} --seed {seed}",
            "runs": runs, "rows": content["campaign"]["rows"],
            "steps": content["campaign"]["steps"], "wall_s": wall, "cpu_s": cpu,
            "campaign_wall_s": content["campaign"]["wall_time_of_last_call_s"],
            "tube_exits": totals["tube_exits"],
            "runs_with_tube_exits": totals["runs_with_tube_exits"],
            "violations": totals["violations"], "qp_failures": totals["qp_failures"],
            "fallbacks": totals["fallbacks"],
            "max_tube_gauge": controller["metrics"]["max_tube_gauge"]["max"]}


def run_campaigns(config: CampaignsConfig) -> dict[str, Any]:
    """Every campaign of the module docstring: ``bench.json``'s ``campaigns`` block."""
    with resources.as_file(resources.files("rlmpc") / "scenarios" / MONTECARLO_SCENARIO
                           ) as scenario:
        montecarlo = time_montecarlo(scenario, config.montecarlo_runs, config.seed)
        spec = CampaignSpec(load_scenario(scenario), config.agreement_runs, (CONTROLLER,),
                            seed=config.seed)
        compared = agreement(spec)
    compared.pop("figures")  # each figure of both; bench.json keeps the totals
    return {"config": asdict(config), "montecarlo": montecarlo, "agreement": compared,
            "certified": certified_campaigns(config.circle_runs, config.eight_runs,
                                             config.eight_steps, config.lap_runs,
                                             config.seed)}
