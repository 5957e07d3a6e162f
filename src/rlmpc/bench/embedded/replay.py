"""The recorded closed loop every embedded entry replays.

It is the exported controller's own timing loop (``rlmpc export``'s test vectors with
``off_model=False``): the paper's robust LMPC, its Python step, on the linear model (Eq. 8)
for 160 steps from the paper's e(0), with disturbances at the vertices of D (seed 0). The
measured errors e(k) are replayed into every program; what each one must return is
recorded beside them:

* robust LMPC: u(k) and u_bar(k) of our step (what CVXPYgen's QP inside the tube law must
  give, to 1e-6);
* standard MPC: our standard MPC's (30 variables) first input at each e(k), the problem
  TinyMPC solves (it has no tube and no Laguerre basis).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..._checks import FloatArray
from ...control.robust import RobustLMPC
from ...model.problem import TrackingProblem
from ...studies.experiment import ExperimentConfig, build_controller
from .programs import c_table

__all__ = ["REPLAY_STEPS", "Replay", "record_replay"]

REPLAY_STEPS = 160  # one lap of the paper's circle


@dataclass(frozen=True, eq=False)
class Replay:
    """The measured errors of the recorded loop and what each controller returned there."""

    e0: FloatArray  # (3,)
    errors: FloatArray  # (K, 3): e(k), the measured error of step k
    feedback: FloatArray  # (K, 2): robust LMPC's u(k)
    nominal_feedback: FloatArray  # (K, 2): robust LMPC's u_bar(k)
    nominal: FloatArray  # (K, 3): robust LMPC's e_bar at step k (the QP's initial state)
    mpc_feedback: FloatArray  # (K, 2): standard MPC's first input at e(k)

    @property
    def steps(self) -> int:
        return int(self.errors.shape[0])

    def header(self, expected: FloatArray) -> str:
        """``replay.h``: the errors and the ``expected`` (K, n) values a program compares."""
        expected = np.asarray(expected, dtype=np.float64)
        return ("/* The recorded closed loop (rlmpc.bench.embedded.replay). */\n"
                f"#define REPLAY_STEPS {self.steps}\n"
                + c_table("replay_e0", self.e0) + c_table("replay_errors", self.errors)
                + c_table("replay_expected", expected))


def record_replay(problem: TrackingProblem, steps: int = REPLAY_STEPS) -> Replay:
    """Record the loop (module docstring) with the same vectors ``rlmpc export`` writes."""
    from ...export.codegen import closed_loop_vectors  # the exported controller's own loop

    e0 = np.array([-0.10, -0.20, -0.20])
    reference = RobustLMPC(problem, native=False)
    vectors = closed_loop_vectors(reference, e0, steps, off_model=False)
    # the nominal state each step planned from: the Python step is deterministic, so a
    # second pass over the same errors reproduces the recorded one
    again = RobustLMPC(problem, native=False)
    again.reset(e0)
    nominal = []
    for e in vectors.errors:
        nominal.append(again.nominal.copy())
        again.step(e)
    mpc = build_controller("mpc", problem, ExperimentConfig())
    mpc.reset(vectors.errors[0])
    mpc_feedback = np.array([mpc.step(e).feedback for e in vectors.errors])
    return Replay(e0=e0, errors=np.asarray(vectors.errors, dtype=np.float64),
                  feedback=vectors.outputs[:, 2:4].copy(),
                  nominal_feedback=vectors.outputs[:, 4:6].copy(),
                  nominal=np.array(nominal), mpc_feedback=mpc_feedback)
