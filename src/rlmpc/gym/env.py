"""One tracking run of a scenario as a Gymnasium environment: the agent picks the feedback.

The environment is the closed loop of :func:`rlmpc.simulate` with the controller taken out.
At sample k = 0, ..., N - 1 (N = ``build.run_steps(scenario)``: one lap of the circle, or the
trajectory to its end) the agent sees the measured error and the reference's velocities and
returns the wheel-speed correction u_k; the plant applies ``w_k = w_ff(k) + u_k``:

.. math::

    o_k = [\\hat e_k, v_r(k), \\omega_r(k)\\,(, \\bar e_k)], \\qquad
    u_k \\in U = \\bigcap_{k<N} [w_{min} - w_{ff}(k), w_{max} - w_{ff}(k)], \\qquad
    r_k = -(e_k^T Q e_k + u_k^T R u_k),

with e_k the TRUE error at the sample u_k is applied (the stage cost of Eq. 12, so the
return is minus the cost a run of :func:`rlmpc.simulate` records), and the measured error
``e_hat_k`` what the plant returns (e_k plus noise when the scenario has measurement noise).

============ ========= ==========================================================
entry        unit      value
============ ========= ==========================================================
0, 1, 2      m, m, rad e_hat_k = [e_x, e_y, e_theta], in the robot frame (Eq. 4)
3            m/s       v_r(k), of ``reference.velocities(k, 1)``
4            rad/s     omega_r(k)
5, 6, 7      m, m, rad e_bar_k (``nominal_state=True`` only): the disturbance-free
                       linear model under the actions applied, ``e_bar_{k+1} =
                       A(k) e_bar_k + B(k) u_k`` from ``e_bar_0 = e_hat_0``
============ ========= ==========================================================

The errors are unbounded in the observation space (no physics bounds them: the linear
plant does not wrap e_theta, measurement noise is Gaussian). The velocities are bounded by
the box of the (v, omega) that wheel speeds within the limits drive under the nominal slip
(Eq. 3): it holds every reference the problem accepts, whose feedforward lies within the
limits. e_bar is the prediction of the model the controllers are built on, not robust
LMPC's tube centre (which follows the nominal input u_bar, not u): on the linear plant
without noise, ``e_k - e_bar_k`` is the response of A(k) to the disturbances alone.

The action space U is the box of feedback corrections that keep both wheels within
``problem.wheel_speed_bounds`` at every sample of the run (on the circle, U of the paper:
``problem.feedback_bounds``). An action outside it by more than
:data:`ACTION_TOLERANCE`, of another shape or not finite is refused with a typed error
(:class:`~rlmpc.errors.ParameterError`, :class:`~rlmpc.errors.ShapeError`) and leaves the
environment as it was: it is never clipped silently (wrap the environment in
``gymnasium.wrappers.ClipAction`` to clip). A wheel acceleration limit of the scenario
is not part of U and not enforced: the controllers keep it, an agent is free not to.

An episode starts with the true error in E and **terminates** when the true error after a
step leaves E, ``max_j (|e_{k+1,j}| - limit_j) > 1e-9`` (the tolerance of
:attr:`rlmpc.ClosedLoopResult.violations`); it is **truncated** after N steps. A step after
either, or before the first reset, raises :class:`~rlmpc.errors.ControllerStateError`.

Errors. The environment raises rlmpc's typed errors itself, before Gymnasium's code runs, so
they are the same bare and through ``gymnasium.make``: a step out of order
:class:`~rlmpc.errors.ControllerStateError`; a bad seed, option, action or constructor
argument :class:`~rlmpc.errors.ParameterError` (:class:`~rlmpc.errors.ShapeError` for a
shape). ``"rlmpc/SlipRobot-v0"`` is registered with ``order_enforce=False`` and
``disable_env_checker=True``, so ``make`` returns the environment itself: Gymnasium's
``OrderEnforcing`` wrapper would answer a step before the first reset with its own
``gymnasium.error.ResetNeeded`` before the environment sees it, and its
``PassiveEnvChecker`` (Gymnasium 1.4) turns a first reset that raised (a bad seed) into a
``TypeError`` at the first step after a good one. The environment passes Gymnasium's full
``check_env``. Gymnasium's errors remain for what is Gymnasium's: an unknown id or keyword
of ``make``, and the wrappers a caller asks for (``gymnasium.make(...,
disable_env_checker=False)``, ``OrderEnforcing(env)``, a vector environment's own checks).
The return of a terminated episode leaves out the costs of the samples it did not run, so
leaving E early can score better than staying in E at a high cost: compare policies whose
episodes all run to truncation, or charge the exit with a reward wrapper.

Seeding. ``reset(seed=s)``, s None or an integer in [0, 2**64 - 1] (Python or NumPy; not a
bool), seeds ``self.np_random`` (Gymnasium's rule); every reset then
draws from it, in this order, the realisation seed s_r (a uint64) and, if the scenario
gives a box ``[campaign] initial_error_low/high``, e(0) uniform in the box (else e(0) is the
scenario's ``initial_error``). The plant is ``make_plant(config, problem,
draw_realisation(config, problem, s_r), s_r)``: the disturbance or slip sequence (and
measurement noise) that :func:`rlmpc.run_experiment` draws for seed s_r. With
``options={"run": j}`` the episode is run j of a campaign with seed
``scenario.campaign_seed`` instead (:mod:`rlmpc.studies.campaign_spec`: s_r =
``SeedSequence([seed, j])``, e(0) from ``SeedSequence([seed, j, 1])``), and ``np_random`` is
not drawn from; ``options={"initial_error": e0}`` sets e(0). The same seed (or run) and
the same actions give the same episode.

``info`` after a step: ``sample`` (k + 1, the sample of the observation), ``wheel_speeds``
w_k, ``feedforward`` w_ff(k), ``feedback`` u_k, ``true_error`` e_{k+1}, ``stage_cost``
(= -reward) and, when the plant records one, ``plant_slip`` (the slip during step k: drawn
by the kinematic robot, measured by MuJoCo). After reset: ``sample`` 0, ``true_error``
e_0, ``realisation_seed`` s_r (a ``numpy.uint64``) and, with the option, ``run`` j.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping
from typing import Any, Literal

import gymnasium
import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray

from .. import limits
from .._checks import FloatArray, show
from ..errors import ControllerStateError, ParameterError, ShapeError
from ..model.plant import NoisyMeasurement
from ..robots.mujoco_robot import MujocoPlant
from ..studies import build
from ..studies.campaign_spec import initial_error as campaign_initial_error
from ..studies.campaign_spec import run_seed
from ..studies.experiment import AnyPlant, draw_realisation, make_plant
from ..studies.scenario import Scenario, load_scenario, paper_scenario
from ..studies.simulation import CONSTRAINT_TOLERANCE

__all__ = ["ACTION_TOLERANCE", "ENV_ID", "RenderMode", "SlipRobotEnv"]

ENV_ID = "rlmpc/SlipRobot-v0"
ACTION_TOLERANCE = 1e-9  # rad/s an action may lie outside the action space (round-off)
RENDER_SIZE = (4.0, 4.0)  # in, at RENDER_DPI: a 320 x 320 pixel frame
RENDER_DPI = 80
_OPTIONS = ("run", "initial_error")

RenderMode = Literal["rgb_array"]


def _scenario_of(scenario: Scenario | str | os.PathLike[str] | None) -> Scenario:
    if scenario is None:
        return paper_scenario()
    if isinstance(scenario, Scenario):
        return scenario
    if isinstance(scenario, (str, os.PathLike)):
        return load_scenario(scenario)
    raise ParameterError(
        f"scenario must be a Scenario, the path of a scenario file (.toml, .yaml) or None "
        f"(the paper's), got {type(scenario).__name__} {show(scenario)}")


def _seed(seed: Any) -> int | None:
    """``seed`` as a Python int in [0, MAX_SEED] (or None), else a ParameterError."""
    if seed is None:
        return None
    if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer)) \
            or not 0 <= seed <= limits.MAX_SEED:
        raise ParameterError(f"seed must be None or an integer in [0, 2**64 - 1], got "
                             f"{type(seed).__name__} {show(seed)}")
    return int(seed)


def _error_box(scenario: Scenario, limit: FloatArray) -> None:
    """Refuse a scenario whose e(0) (or box of e(0)) reaches outside E."""
    low, high = scenario.initial_error_low, scenario.initial_error_high
    given = [("campaign.initial_error_low", low), ("campaign.initial_error_high", high)] \
        if low is not None and high is not None else [("run.initial_error",
                                                       scenario.initial_error)]
    for key, value in given:
        if np.any(np.abs(np.asarray(value)) > limit + CONSTRAINT_TOLERANCE):
            raise ParameterError(
                f"the scenario's {key} = {show(list(value))} lies outside E (|e| <= "
                f"{limit.tolist()}); an episode starts inside E: bring it within the limits")


class SlipRobotEnv(gymnasium.Env[NDArray[np.float64], NDArray[np.float64]]):
    """A differential-drive robot tracking the scenario's reference; the action is the
    feedback u = w - w_ff (module docstring: observation, action, reward, episode, seeding).

    Args:
        scenario: a :class:`~rlmpc.Scenario`, the path of a scenario file, or None for
            :func:`rlmpc.paper_scenario`; its plant (linear model, kinematic slipping robot
            or MuJoCo robot) is the environment's. A scenario with a campaign grid is one
            environment per grid point: pass ``grid_point``.
        nominal_state: append e_bar, the disturbance-free model's error, to the observation.
        render_mode: None or "rgb_array" (the robot's path against the reference, a
            320 x 320 x 3 uint8 frame).
        grid_point: for a scenario with a campaign grid, the index of its point
            (``scenario.grid_points()``, first key varying slowest).
    """

    # Gymnasium reads the class attribute (make() checks render_mode against it); each
    # instance replaces it with its own render_fps = 1 / Ts.
    metadata: dict[str, Any] = {"render_modes": ["rgb_array"], "render_fps": 5}  # noqa: RUF012

    def __init__(self, scenario: Scenario | str | os.PathLike[str] | None = None,
                 nominal_state: bool = False, render_mode: RenderMode | None = None,
                 grid_point: int | None = None) -> None:
        scenario = _scenario_of(scenario)
        points = scenario.grid_points()
        if grid_point is not None:
            if (isinstance(grid_point, bool) or not isinstance(grid_point, (int, np.integer))
                    or not 0 <= grid_point < len(points)):
                raise ParameterError(
                    f"grid_point must be an integer in [0, {len(points)}) (the scenario's grid "
                    f"points), got {show(grid_point)}")
            scenario = scenario.at(points[int(grid_point)])
        elif scenario.grid:
            names = ", ".join(name for name, _ in scenario.grid)
            raise ParameterError(
                f"the scenario has a campaign grid over {names} ({len(points)} points); an "
                f"environment is one point of it: pass grid_point = 0..{len(points) - 1}")
        if not isinstance(nominal_state, (bool, np.bool_)):
            raise ParameterError(f"nominal_state must be True or False, got {show(nominal_state)}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ParameterError(
                f"render_mode must be None or 'rgb_array', got {show(render_mode)}")
        self.scenario = scenario
        self.problem = build.problem(scenario)  # once: a profiled path is re-timed for its tube
        self.config = build.experiment_config(scenario)
        self.nominal_state = bool(nominal_state)
        self.render_mode = render_mode
        problem, model = self.problem, self.problem.model
        steps = self.config.steps
        samples = getattr(model.reference, "steps", None)
        if samples is not None and steps > samples:
            raise ParameterError(
                f"the scenario runs {steps} steps but its reference ends after {samples} "
                f"samples; set steps <= {samples} (or leave it out: the whole trajectory)")
        _error_box(scenario, problem.error_limit)
        self.steps = steps
        if model.time_varying:
            self._feedforward = model.feedforward_along(0, steps)
            self._a, self._b = model.matrices_along(0, steps)
            lower, upper = problem.feedback_bounds_along(0, steps)
            low, high = np.max(lower, axis=0), np.min(upper, axis=0)
        else:
            # The circle's constants, exactly the ones LinearPlant and the controllers use.
            self._feedforward = np.tile(model.feedforward, (steps, 1))
            a, b = model.matrices
            self._a, self._b = np.broadcast_to(a, (steps, 3, 3)), np.broadcast_to(b, (steps, 3, 2))
            low, high = problem.feedback_bounds
        # Invariant: w_min < w_ff(k) < w_max at every sample (TrackingProblem checks it), so
        # 0 lies inside U and low < high.
        self.action_space = spaces.Box(low, high, dtype=np.float64)
        self._low, self._high = self.action_space.low, self.action_space.high
        speeds, turn_rates = model.reference.velocities(0, steps + 1)
        self._velocities = np.column_stack([speeds, turn_rates])
        # (v_r, omega_r) within what the wheel limits can drive under the nominal slip (the
        # box around the image of [w_min, w_max]^2), joined with the run's own velocities so
        # that round-off cannot put a sample outside.
        w_min, w_max = problem.wheel_speed_bounds
        corners = np.array([model.robot.body_velocity((left, right))
                            for left in (w_min, w_max) for right in (w_min, w_max)])
        velocity_low = np.minimum(corners.min(axis=0), self._velocities.min(axis=0))
        velocity_high = np.maximum(corners.max(axis=0), self._velocities.max(axis=0))
        free = np.full(6 if self.nominal_state else 3, np.inf)
        self.observation_space = spaces.Box(
            np.concatenate([-free[:3], velocity_low, -free[3:]]),
            np.concatenate([free[:3], velocity_high, free[3:]]), dtype=np.float64)
        self.metadata = {**type(self).metadata, "render_fps": 1.0 / model.ts}
        self._limit = problem.error_limit
        self._q, self._r = problem.q, problem.r
        self._engine: MujocoPlant | None = None  # the MuJoCo robot, built once
        self._plant: AnyPlant | None = None
        self._k = 0
        self._true = np.zeros(3)
        self._nominal = np.zeros(3)
        self._ended: str | None = "reset() has not been called"
        self._poses: list[FloatArray] = []
        self._figure: Any = None

    # --- episode ---------------------------------------------------------------------

    @property
    def sample(self) -> int:
        """k, the sample of the last observation (the next action is applied at it)."""
        return self._k

    @property
    def plant(self) -> AnyPlant | None:
        """The episode's plant (None before the first reset)."""
        return self._plant

    def _make_plant(self, seed: int) -> AnyPlant:
        config = self.config
        if config.plant != "mujoco":
            return make_plant(config, self.problem, draw_realisation(config, self.problem,
                                                                     seed), seed)
        # The MuJoCo model takes about 0.2 s to build and its reset restores every state,
        # so one engine serves every episode; noise is seeded as make_plant seeds it.
        if self._engine is None:
            self._engine = MujocoPlant(self.problem.model, config.mujoco)
        noise = config.plant_spec.measurement_noise
        if noise is None:
            return self._engine
        noise_seed = int(np.random.SeedSequence([seed, 2]).generate_state(1, np.uint32)[0])
        return NoisyMeasurement(self._engine, noise, noise_seed)  # type: ignore[arg-type]

    def _initial_error(self, given: Any) -> FloatArray:
        try:
            e0 = np.array(given, dtype=np.float64)
        except (TypeError, ValueError, OverflowError):
            e0 = None
        if e0 is None or e0.shape != (3,):
            raise ShapeError(f"options['initial_error'] must be 3 numbers [e_x m, e_y m, "
                             f"e_theta rad], got {show(given)}")
        if not np.isfinite(e0).all():
            raise ParameterError(f"options['initial_error'] must be finite, got {e0.tolist()}")
        if np.any(np.abs(e0) > self._limit + CONSTRAINT_TOLERANCE):
            raise ParameterError(
                f"options['initial_error'] = {e0.tolist()} lies outside E (|e| <= "
                f"{self._limit.tolist()}); an episode starts inside E")
        return e0

    def reset(self, *, seed: int | None = None,
              options: dict[str, Any] | None = None) -> tuple[FloatArray, dict[str, Any]]:
        """Start an episode (module docstring, "Seeding"): a new plant realisation and e(0).

        ``options`` may hold ``run`` (an integer j >= 0: run j of the scenario's campaign)
        and ``initial_error`` ([e_x, e_y, e_theta] inside E). A seed that is not None or an
        integer in [0, 2**64 - 1] is a ParameterError (not Gymnasium's error)."""
        super().reset(seed=_seed(seed))
        options = {} if options is None else options
        if not isinstance(options, Mapping):
            raise ParameterError(f"options must be a dict or None, got {show(options)}")
        unknown = [key for key in options if key not in _OPTIONS]
        if unknown:
            raise ParameterError(f"unknown reset option {show(unknown[0])}; allowed: "
                                 f"{', '.join(_OPTIONS)}")
        run = options.get("run")
        if run is not None and (isinstance(run, bool) or not isinstance(run, (int, np.integer))
                                or not 0 <= run < limits.MAX_RUNS):
            raise ParameterError(f"options['run'] must be an integer in [0, "
                                 f"{limits.MAX_RUNS:,}) (a campaign's run), got {show(run)}")
        scenario = self.scenario
        # The draws come first, e(0) given or not, so a seed gives one plant sequence.
        if run is None:
            realisation_seed = int(self.np_random.integers(0, 2**64, dtype=np.uint64))
            low, high = scenario.initial_error_low, scenario.initial_error_high
            e0 = np.array(scenario.initial_error, dtype=np.float64) if low is None or \
                high is None else self.np_random.uniform(np.asarray(low), np.asarray(high))
        else:
            run = int(run)
            realisation_seed = run_seed(scenario.campaign_seed, run)
            e0 = campaign_initial_error(scenario, scenario.campaign_seed, run)
        if "initial_error" in options:
            e0 = self._initial_error(options["initial_error"])
        plant = self._make_plant(realisation_seed)
        measured = np.array(plant.reset(e0), dtype=np.float64)
        self._plant = plant
        self._k = 0
        self._true = np.array(plant.error, dtype=np.float64)
        self._nominal = measured.copy()
        self._ended = None
        self._poses = [np.array(plant.pose)] if self.render_mode is not None else []
        # A numpy uint64, so a vector environment can batch it (its int arrays are int64).
        info: dict[str, Any] = {"sample": 0, "true_error": self._true.copy(),
                                "realisation_seed": np.uint64(realisation_seed)}
        if run is not None:
            info["run"] = run
        return self._observation(measured), info

    def _observation(self, measured: FloatArray) -> FloatArray:
        parts = [measured, self._velocities[self._k]]
        if self.nominal_state:
            parts.append(self._nominal)
        return np.concatenate(parts)

    def _action(self, action: Any) -> FloatArray:
        """u as a new float64 (2,) array inside the action space, or a typed error."""
        try:
            u = np.array(action, dtype=np.float64)
        except (TypeError, ValueError, OverflowError):
            u = None
        if u is None or u.shape != (2,):
            got = show(action) if u is None else f"shape {u.shape}: {show(action)}"
            raise ShapeError(f"an action must be 2 numbers [u_l, u_r] (rad/s, added to the "
                             f"feedforward), got {got}")
        if not np.isfinite(u).all():
            raise ParameterError(f"the action {u.tolist()} rad/s is not finite")
        excess = float(np.max(np.maximum(self._low - u, u - self._high)))
        if excess > ACTION_TOLERANCE:
            raise ParameterError(
                f"the action {u.tolist()} rad/s lies {excess:.3g} rad/s outside the action "
                f"space [{self._low.tolist()}, {self._high.tolist()}] (the wheel limits "
                "minus the feedforward); keep actions in env.action_space or wrap the "
                "environment in gymnasium.wrappers.ClipAction")
        return u

    def step(self, action: Any) -> tuple[FloatArray, float, bool, bool, dict[str, Any]]:
        """Apply ``w = w_ff(k) + action`` for one sample (module docstring)."""
        if self._ended is not None or self._plant is None:
            raise ControllerStateError(f"the episode is over ({self._ended}); call reset() "
                                       "to start another")
        u = self._action(action)
        k, plant = self._k, self._plant
        feedforward = self._feedforward[k].copy()
        wheels = feedforward + u
        e = self._true
        cost = float(e @ self._q @ e + u @ self._r @ u)
        measured = np.array(plant.step(k, wheels), dtype=np.float64)
        self._true = np.array(plant.error, dtype=np.float64)
        if self.nominal_state:
            self._nominal = self._a[k] @ self._nominal + self._b[k] @ u
        self._k = k + 1
        if self.render_mode is not None:
            self._poses.append(np.array(plant.pose))
        terminated = bool(np.max(np.abs(self._true) - self._limit) > CONSTRAINT_TOLERANCE)
        truncated = self._k >= self.steps
        if terminated:
            self._ended = f"terminated at sample {self._k}: the true error left E"
        elif truncated:
            self._ended = f"truncated after the run's {self.steps} steps"
        info: dict[str, Any] = {"sample": self._k, "wheel_speeds": wheels,
                                "feedforward": feedforward, "feedback": u,
                                "true_error": self._true.copy(), "stage_cost": cost}
        slips = getattr(plant, "slip_record", None)
        if slips is not None and len(slips):
            info["plant_slip"] = np.array(slips[-1], dtype=np.float64)
        return self._observation(measured), -cost, terminated, truncated, info

    # --- rendering -------------------------------------------------------------------

    def render(self) -> NDArray[np.uint8] | None:  # type: ignore[override]
        """The robot's path so far (and its heading) over the run's reference path, as an
        H x W x 3 uint8 frame; None without ``render_mode="rgb_array"``."""
        if self.render_mode is None:
            return None
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        if self._figure is None:
            figure = Figure(figsize=RENDER_SIZE, dpi=RENDER_DPI)
            FigureCanvasAgg(figure)
            times = self.problem.model.ts * np.arange(self.steps + 1, dtype=np.float64)
            self._figure = (figure, figure.add_subplot(),
                            self.problem.model.reference.pose(times))
        figure, axes, reference = self._figure
        axes.clear()
        axes.plot(reference[:, 0], reference[:, 1], color="0.6", linestyle="--", linewidth=1)
        if self._poses:
            path = np.array(self._poses)
            x, y, theta = path[-1]
            axes.plot(path[:, 0], path[:, 1], color="C0", linewidth=1.5)
            span = 0.05 * float(np.ptp(reference[:, :2], axis=0).max() or 1.0)
            axes.arrow(x, y, span * math.cos(theta), span * math.sin(theta), color="C3",
                       width=0.2 * span, length_includes_head=True)
        axes.set_aspect("equal", adjustable="datalim")
        axes.set_title(f"k = {self._k} of {self.steps}", fontsize=9)
        axes.tick_params(labelsize=7)
        figure.canvas.draw()
        return np.array(figure.canvas.buffer_rgba())[..., :3]

    def close(self) -> None:
        self._figure = None

