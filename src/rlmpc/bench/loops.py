"""The closed loops the entries are timed in: one entry's controller on the linear plant
(Eq. 8) in episodes, its timed steps and records; DAQP alone on robust LMPC's QPs (the
floor); the share of steps with an active constraint."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .._checks import FloatArray
from ..control.qp import CondensedQP, TimeVaryingQP
from ..control.robust import RobustLMPC
from ..control.step import ControlStep
from ..model.plant import LinearPlant, draw_disturbances
from .scenarios import BenchScenario

__all__ = ["ACTIVE_TOLERANCE", "DaqpFloor", "Loop", "active_share", "run_controller"]

ACTIVE_TOLERANCE = 1e-7  # a constraint row within this of its bound counts as active


@dataclass(eq=False)
class Loop:
    """One entry's closed loop: its controller, plant, episode counter and records."""

    name: str
    controller: Any
    scenario: BenchScenario
    seed: int
    qp: CondensedQP | None  # the QP whose rows decide "active", if the entry has one
    times: list[float] = field(default_factory=list)
    inside: list[float] = field(default_factory=list)
    iterations: list[int] = field(default_factory=list)
    # (applied plan, QP's initial state, sample of the episode): the sample picks the window
    applied: list[tuple[FloatArray | None, FloatArray, int]] = field(default_factory=list)
    wheel_commands: list[FloatArray] = field(default_factory=list)
    failures: int = 0
    episode: int = -1
    k: int = 0
    plant: LinearPlant | None = None

    def start_episode(self) -> None:
        self.episode += 1
        scenario = self.scenario
        sequence = draw_disturbances(scenario.problem.disturbance, scenario.episode_steps,
                                     self.seed + self.episode)
        self.plant = LinearPlant(scenario.problem.model, sequence)
        e0 = scenario.initial_errors[self.episode % len(scenario.initial_errors)]
        self.controller.reset(self.plant.reset(e0))
        self.k = 0

    def error(self) -> FloatArray:
        if self.plant is None or self.k == self.scenario.episode_steps:
            self.start_episode()
        assert self.plant is not None
        return self.plant.error

    def advance(self, command: ControlStep) -> None:
        assert self.plant is not None
        self.plant.step(self.k, command.wheel_speeds)
        self.k += 1


def _is_active(qp: CondensedQP, eta: FloatArray | None, e0: FloatArray, k: int) -> bool:
    if eta is None:
        return False
    if isinstance(qp, TimeVaryingQP):
        qp.select(k)  # sample k's window: its rows and bounds
    _, lower, upper = qp.data(e0)
    rows = qp.constraints @ eta
    return bool(np.min(np.minimum(rows - lower, upper - rows)) <= ACTIVE_TOLERANCE)


def active_share(loop: Loop) -> float | None:
    """Share of timed steps with a constraint active at the applied plan (QP entries), or
    with a wheel command on its bound (do-mpc)."""
    if loop.qp is not None:
        qp = loop.qp
        return float(np.mean([_is_active(qp, eta, e0, k) for eta, e0, k in loop.applied]))
    if not loop.wheel_commands:
        return None
    low, high = loop.scenario.problem.wheel_speed_bounds
    w = np.array(loop.wheel_commands)
    return float(np.mean(np.any(np.minimum(w - low, high - w) <= 1e-6, axis=1)))


def run_controller(loop: Loop, count: int, timed: bool) -> None:
    clock = time.perf_counter
    controller = loop.controller
    robust = getattr(controller, "robust", False)
    for _ in range(count):
        e = loop.error()
        e0 = controller.nominal.copy() if robust else e
        sample = loop.k  # every controller is reset at the episode's start: k is its sample
        start = clock()
        command = controller.step(e)
        elapsed = clock() - start
        if timed:
            loop.times.append(elapsed)
            loop.inside.append(command.solve_time)
            loop.iterations.append(command.iterations)
            loop.failures += int(command.status != 0)
            # kept for the active-set share, evaluated after the run
            loop.applied.append((getattr(controller, "plan", None), e0, sample))
            loop.wheel_commands.append(command.wheel_speeds)
        loop.advance(command)


class DaqpFloor:
    """DAQP alone on robust LMPC's QPs: a shadow robust LMPC produces e_bar, the floor's own
    ``daqp.Model`` (set up like ours) solves the QP from it. On a time-varying problem the
    floor, like ours, updates its model with each sample's H and C (the window's condensing
    is not part of the floor)."""

    def __init__(self, scenario: BenchScenario, seed: int) -> None:
        self.shadow = Loop("shadow", RobustLMPC(scenario.problem), scenario, seed, None)
        self.qp = self.shadow.controller.qp
        self.time_varying = isinstance(self.qp, TimeVaryingQP)
        self.model = self.qp.new_daqp_model()
        self.window = 0  # the window the floor's model holds (a trajectory's: as ours)
        self.call = Loop("daqp_call", None, scenario, seed, self.qp)

    def run(self, count: int, timed: bool) -> None:
        """``count`` calls. The shadow first produces this block's QPs (untimed); the calls
        then run back to back, so the floor is measured with warm caches: a lower bound."""
        shadow, model, qp = self.shadow, self.model, self.qp
        block = []
        for _ in range(count):
            e = shadow.error()
            nominal, sample = shadow.controller.nominal, shadow.k
            if self.time_varying:
                qp.select(sample)  # the window the shadow's step is about to solve
            block.append((nominal, sample, *qp.data(nominal),
                          (qp.hessian, qp.constraints) if self.time_varying else None))
            shadow.advance(shadow.controller.step(e))
        clock = time.perf_counter
        for nominal, sample, f, lower, upper, window in block:
            start = clock()
            if window is not None and sample != self.window:  # H and C of the new window
                model.update(H=window[0], A=window[1])
                self.window = sample
            model.update(f=f, bupper=upper, blower=lower)
            eta, _, exitflag, info = model.solve()
            elapsed = clock() - start
            if timed:
                self.call.times.append(elapsed)
                self.call.inside.append(info["solve_time"])
                self.call.iterations.append(info["iterations"])
                self.call.failures += int(exitflag != 1)
                self.call.applied.append((eta, nominal, sample))
