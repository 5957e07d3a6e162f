"""rlmpc's controllers as policies of :class:`~rlmpc.gym.env.SlipRobotEnv`, and their returns.

A controller maps the measured error to total wheel speeds ``w = w_ff + u``; the
environment's action is the feedback u. So :class:`ControllerPolicy` is

.. math:: \\pi(o_k) = u_k = \\mathrm{controller.step}(\\hat e_k).\\mathrm{feedback},
          \\quad \\hat e_k = o_k[0:3],

with the controller reset on the first observation of an episode. Its u lies in the
environment's action space whenever the controller's command guard keeps the wheels within
their limits (always on the circle, where U is the same at every sample). On a trajectory
the space is the intersection of the samples' U(k), so a u that uses a sample's wider U(k)
to its edge can lie outside it: the environment then refuses it (it never clips silently).

:func:`evaluate` runs a policy for one episode per seed and returns the episodes' returns
``sum_k r_k``, lengths and terminations.
"""

from __future__ import annotations

import inspect
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any, Protocol

import gymnasium
import numpy as np
from numpy.typing import ArrayLike, NDArray

from .. import limits
from .._checks import FloatArray, show
from ..control.step import ControlStep
from ..errors import ParameterError, ShapeError

__all__ = ["ControllerPolicy", "Evaluation", "evaluate"]


class Controller(Protocol):
    """What a policy needs of a controller: LMPC, RobustLMPC, SlipAdaptiveController."""

    def reset(self, error: ArrayLike) -> None: ...

    def step(self, error: ArrayLike) -> ControlStep: ...


def _observed_error(observation: ArrayLike) -> FloatArray:
    """e_hat = observation[0:3], a new float64 array."""
    try:
        o = np.asarray(observation, dtype=np.float64)
    except (TypeError, ValueError, OverflowError):
        o = None
    if o is None or o.ndim != 1 or o.size < 3:
        raise ShapeError(f"an observation must be a vector [e_x, e_y, e_theta, v_r, omega_r, "
                         f"...] of SlipRobotEnv, got {show(observation)}")
    return o[:3].copy()


class ControllerPolicy:
    """An rlmpc controller as a policy: ``policy(observation) -> u`` (module docstring).

    Call :meth:`reset` with the first observation (and info) of every episode. The
    controller is the one given (not a copy): its state is the policy's.
    """

    def __init__(self, controller: Controller) -> None:
        if not (callable(getattr(controller, "reset", None))
                and callable(getattr(controller, "step", None))):
            raise ParameterError(
                f"controller must have reset(e0) and step(e) -> ControlStep (an rlmpc LMPC, "
                f"RobustLMPC or SlipAdaptiveController), got {show(controller)}")
        self.controller = controller
        self._takes_start = "start" in inspect.signature(controller.reset).parameters

    def reset(self, observation: ArrayLike, info: dict[str, Any] | None = None) -> None:
        """Reset the controller on the observed error, at sample ``info["sample"]`` of the
        reference (0 without info): a controller may take over in the middle of a run."""
        e = _observed_error(observation)
        start = 0 if info is None else info.get("sample", 0)
        if start == 0:
            self.controller.reset(e)
        elif self._takes_start:
            self.controller.reset(e, start=start)  # type: ignore[call-arg]
        else:
            raise ParameterError(
                f"the controller's reset takes no start sample, but the episode is at sample "
                f"{show(start)}; reset the policy on the episode's first observation")

    def __call__(self, observation: ArrayLike) -> FloatArray:
        """u = controller.step(e_hat).feedback, a new float64 (2,) array."""
        feedback = self.controller.step(_observed_error(observation)).feedback
        return np.array(feedback, dtype=np.float64)


Policy = Callable[[Any], Any]


@dataclass(frozen=True, eq=False)
class Evaluation:
    """One episode per seed: ``returns`` sum_k r_k, ``lengths`` steps run, ``terminated``
    whether the episode ended by leaving E (else it was truncated)."""

    seeds: tuple[int, ...]
    returns: FloatArray
    lengths: NDArray[np.int64]
    terminated: NDArray[np.bool_]

    @property
    def mean_return(self) -> float:
        return float(np.mean(self.returns))


def evaluate(env: gymnasium.Env[Any, Any], policy: Policy, seeds: Iterable[int],
             options: dict[str, Any] | None = None) -> Evaluation:
    """Run ``policy`` for one episode per seed, ``env.reset(seed=s, options=options)``;
    a policy with a ``reset(observation, info)`` method is reset on each first observation."""
    chosen: list[int] = []
    for seed in seeds:
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
            raise ParameterError(f"seeds must be integers >= 0, got {show(seed)}")
        chosen.append(int(seed))
        if len(chosen) > limits.MAX_RUNS:
            raise ParameterError(f"evaluate runs at most {limits.MAX_RUNS:,} episodes "
                                 "(rlmpc.limits); split the seeds")
    reset = getattr(policy, "reset", None)
    returns, lengths, terminations = [], [], []
    for seed in chosen:
        observation, info = env.reset(seed=seed, options=options)
        if callable(reset):
            reset(observation, info)
        total, steps, terminated, truncated = 0.0, 0, False, False
        while not (terminated or truncated):
            observation, reward, terminated, truncated, info = env.step(policy(observation))
            total += float(reward)
            steps += 1
        returns.append(total)
        lengths.append(steps)
        terminations.append(bool(terminated))
    return Evaluation(tuple(chosen), np.array(returns, dtype=np.float64),
                      np.array(lengths, dtype=np.int64), np.array(terminations, dtype=bool))
