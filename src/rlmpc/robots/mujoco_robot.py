"""A physics-engine plant: the differential-drive robot simulated in MuJoCo.

:class:`MujocoPlant` is a drop-in replacement for :class:`rlmpc.model.plant.NonlinearPlant` in
:func:`rlmpc.simulate`. Where NonlinearPlant imposes a drawn slip on the kinematic model of
:mod:`rlmpc.model.robot`, here slip is not injected: it emerges from Coulomb friction between
the wheels and the floor, the wheel torque limit and a ground drag on the chassis, and it
is measured.

Physical model
--------------
- Chassis: a rigid body on a free joint. Its frame origin is the midpoint of the wheel
  axle, at height r; its mass sits behind the axle, towards the caster, so the robot
  rests on three points.
- Wheels: two bodies on hinge joints about the chassis y axis, at y = +h/2 (left) and
  y = -h/2 (right). Their collision geometry is a SPHERE of radius r: a sphere touches a
  plane at one point directly below its centre, whereas a cylinder touches it at several
  points that scrub against each other in a turn, a yaw loss that is not slip.
- Caster: a small frictionless sphere (condim 1) behind the axle, for static stability.
- Floor: a plane with sliding friction mu. The contact combination rules of MuJoCo
  (Modeling chapter, "Contact parameters") take condim and friction from the geom of
  higher ``priority``: the floor (priority 1) outranks the wheels (0), so mu is the
  floor's; the caster (2) outranks the floor, so its contact stays frictionless.
- Floor stiffness: the floor's ``solref`` time constant is 2 timesteps, the stiffest
  MuJoCo integrates stably (XML reference, solref: "at least two times larger than the
  simulation time step"); the resting penetration scales with its square, so the loaded
  wheels sink about 0.02 mm instead of 0.4 mm with the default 0.02 s.
- Friction: ``cone="elliptic"`` with a large ``impratio`` makes the frictional
  constraints much harder than the normal ones, which suppresses the creep that MuJoCo's
  soft contacts otherwise show inside the friction cone (XML reference, option/impratio;
  Modeling chapter, "Solver settings": "elliptic cones, large impratio, and the Newton
  algorithm with very small tolerance").
- Wheel drives: velocity servos (``<velocity>`` actuators), torque
  ``tau = clamp(kv (w_cmd - w), -tau_max, tau_max)`` in N m, where ``w_cmd`` is the total
  wheel speed the controller sends (``ctrl``) and ``tau_max`` the ``forcerange``.
- Ground drag: a horizontal force ``F = -c v`` on the chassis at the axle midpoint, v
  the velocity of that point along the chassis x and y axes, c in N s/m. It is built from
  two bias-only ``<general>`` actuators with a site transmission (gear along the site x
  and y axes, ``biasprm = [0, 0, -c]``), so MuJoCo integrates it inside ``mj_step`` with
  the ``implicitfast`` integrator, like the servos' damping. It is not free-joint
  damping: that damps the yaw rate with the same coefficient, a turning resistance the
  robot does not have. ``data.actuator_force`` rows 0 and 1 are the wheel torques, rows 2
  and 3 the drag forces (N).

Measured slip
-------------
During step k the slip of wheel j is measured from displacements over the step,

.. math:: i_j = 1 - \\frac{s_j}{r \\, \\Delta\\varphi_j},

with ``Delta phi_j`` the wheel's rotation (hinge angle) over the step and ``s_j`` the
distance its contact point moved along the chassis heading. ``s_j`` is accumulated over
chunks of at most :data:`CHUNK_DURATION` seconds: over a chunk with heading change
``dtheta`` and chord c, the chassis advances ``c . (cos, sin)(theta + dtheta/2) /
sinc(dtheta / 2)`` (the inverse of :func:`rlmpc.model.robot.arc_step`), and the contact point
at lateral offset +-h/2 advances that minus/plus ``dtheta h / 2``. So i is the ratio of
step-mean speeds, ``1 - mean ground speed / (r mean wheel speed)``, as in Eq. (2). A wheel
whose mean speed over the step is below :data:`SLIP_SPEED_FLOOR` has no defined slip:
NaN is recorded. The rolling radius of a loaded sphere is r minus its contact
penetration, so a wheel rolling without sliding measures a slip of about +0.0002 with the
default parameters, not exactly 0.

Behaviour to expect: below the traction limit (drag c v_r < mu N) the wheels roll and the
slip is near 0; beyond it they slide, the robot settles at the speed where the drag equals
the sliding friction, ``v = mu N / c``, and the slip ``1 - v / (r w)`` grows as mu drops.
A sliding wheel has used up its friction cone, so it has no lateral grip, and the caster
has none either: while both wheels slide the heading is unstable and the robot spins up
over a few seconds, as a real one on ice would.

Checked before the model is built
---------------------------------
:class:`MujocoRobot` refuses, with a :class:`~rlmpc.errors.ParameterError` naming the
field, the value and the limit (:mod:`rlmpc.limits`): masses outside [MIN_MASS, MAX_MASS],
a timestep outside [MIN_PHYSICS_TIMESTEP, MAX_PHYSICS_TIMESTEP], torque limit, servo gain,
drag and friction past MAX_TORQUE, MAX_SERVO_GAIN, MAX_GROUND_DRAG, MAX_FRICTION, and a
drag that removes more than MAX_DRAG_RATE times the chassis velocity in one physics step;
:meth:`MujocoRobot.substeps` more than MAX_PHYSICS_SUBSTEPS physics steps per sample;
:class:`MujocoPlant` a torque limit that turns a free wheel more than MAX_WHEEL_KICK rad
in one physics step (it depends on r). The two stability bounds are measured (MuJoCo
diverges past them on the paper's robot), so a combination inside every bound may still
diverge: that is refused when it happens, with the same error.

MuJoCo's own messages never reach the user: while the plant calls MuJoCo it installs a
warning handler (``mujoco.set_mju_user_warning``, the previous one is restored after each
call), so MuJoCo neither prints its ``WARNING: ...`` line to stderr nor appends it to
``MUJOCO_LOG.TXT`` in the current directory; a warning (a diverging simulation, a full
contact buffer) becomes a :class:`~rlmpc.errors.ParameterError` quoting it, and a model
MuJoCo refuses to compile, one quoting MuJoCo's reason. The handler is process-wide while
it is installed: do not step two plants in two threads at once.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from .. import limits
from .._checks import FloatArray, as_vector, check_finite_scalar, check_positive
from ..errors import DependencyError, ParameterError
from ..model.error_model import ErrorModel, pose_from_error, tracking_error, wrap_angle

__all__ = [
    "CHUNK_DURATION",
    "SLIP_SPEED_FLOOR",
    "MujocoPlant",
    "MujocoRobot",
    "mujoco_robot_xml",
]

SLIP_SPEED_FLOOR = 0.1  # rad/s: below this mean wheel speed a step's slip is NaN
CHUNK_DURATION = 0.05  # s: longest stretch of physics between two heading unwraps
SETTLE_TIME = 0.5  # s: rest simulated once at construction to find the loaded height

# Geometry of the parts the robot's ErrorModel does not fix, as fractions of r and h.
_CASTER_RADIUS = 0.4  # x r
_CASTER_MASS = 0.01  # x wheel_mass
_STEP_COST = 8e-6  # s: one physics step of this model on one core (measured, 6-10 us)
# Field, range, unit and the reason of the range (rlmpc.limits), checked by MujocoRobot.
_RANGES = (
    ("chassis_mass", limits.MIN_MASS, limits.MAX_MASS, "kg", "MIN_MASS, MAX_MASS"),
    ("wheel_mass", limits.MIN_MASS, limits.MAX_MASS, "kg", "MIN_MASS, MAX_MASS"),
    ("friction", 0.0, limits.MAX_FRICTION, "", "MAX_FRICTION"),
    ("ground_drag", 0.0, limits.MAX_GROUND_DRAG, "N s/m", "MAX_GROUND_DRAG"),
    ("torque_limit", 0.0, limits.MAX_TORQUE, "N m", "MAX_TORQUE"),
    ("servo_gain", 0.0, limits.MAX_SERVO_GAIN, "N m s/rad", "MAX_SERVO_GAIN"),
    ("timestep", limits.MIN_PHYSICS_TIMESTEP, limits.MAX_PHYSICS_TIMESTEP, "s",
     "MIN_PHYSICS_TIMESTEP: a sample of thousands of physics steps; MAX_PHYSICS_TIMESTEP: "
     "a floor softer than MuJoCo's default"),
    ("impratio", 1.0, limits.MAX_PHYSICAL, "", "MAX_PHYSICAL"),
)
_CHASSIS_HALF = (0.5, 0.35, 0.3)  # half-lengths (x (r + h/2), x h, x r)


def _mujoco() -> Any:
    """The mujoco module, or a DependencyError saying how to install it."""
    try:
        import mujoco
    except ImportError:
        raise DependencyError(
            'MujocoPlant needs the optional package mujoco; install it with: '
            'pip install "rlmpc[mujoco]"'
        ) from None
    return mujoco


@dataclass(frozen=True)
class MujocoRobot:
    """Physical parameters of the simulated robot (its r and h come from the ErrorModel).

    Attributes:
        chassis_mass: mass of the chassis, kg.
        wheel_mass: mass of each wheel, kg (inertia of a solid sphere of radius r).
        friction: mu, sliding friction coefficient of the floor (> 0).
        ground_drag: c, horizontal resistance ``F = -c v`` on the chassis, N s/m (>= 0;
            0 disables it).
        torque_limit: tau_max, the wheel servos' ``forcerange`` is [-tau_max, tau_max], N m.
        servo_gain: kv, velocity servo gain, N m s/rad (torque per rad/s of speed error).
        timestep: physics timestep, s; the sampling time Ts must be a whole multiple.
        impratio: frictional-to-normal constraint impedance ratio (>= 1; larger is
            stiffer friction).

    The defaults are a small robot (1.2 kg in all) on a grippy floor: the drag asks for
    0.3 N of traction at the paper's 0.59 m/s, a third of what mu = 0.1 grips; a torque
    of 0.3 N m slides a wheel on mu = 1 (about 5 N of load at 0.05 m); with kv = 0.5 a
    wheel turns about 0.01 rad/s slower than its target per 0.005 N m it delivers.
    """

    chassis_mass: float = 1.0  # kg
    wheel_mass: float = 0.1  # kg
    friction: float = 1.0  # dimensionless
    ground_drag: float = 0.5  # N s/m
    torque_limit: float = 0.3  # N m
    servo_gain: float = 0.5  # N m s/rad
    timestep: float = 0.002  # s
    impratio: float = 100.0  # dimensionless

    def __post_init__(self) -> None:
        for name, unit in (("chassis_mass", "kg"), ("wheel_mass", "kg"), ("friction", ""),
                           ("torque_limit", "N m"), ("servo_gain", "N m s/rad"),
                           ("timestep", "s")):
            object.__setattr__(self, name, check_positive(getattr(self, name), name, unit))
        drag = check_finite_scalar(self.ground_drag, "ground_drag")
        if drag < 0.0:
            raise ParameterError(f"ground_drag must be >= 0 N s/m (0 disables it), got {drag}")
        object.__setattr__(self, "ground_drag", drag)
        ratio = check_finite_scalar(self.impratio, "impratio")
        if ratio < 1.0:
            raise ParameterError(
                f"impratio must be >= 1 (friction at least as stiff as contact), got {ratio}"
            )
        object.__setattr__(self, "impratio", ratio)
        for name, low, high, unit, why in _RANGES:
            value = getattr(self, name)
            if not low <= value <= high:
                raise ParameterError(
                    f"{name} = {value} {unit} is outside [{low:g}, {high:g}] {unit} "
                    f"(rlmpc.limits: {why}); choose a {name} in that range".replace("  ", " "))
        rate = drag * self.timestep / self.total_mass
        if rate > limits.MAX_DRAG_RATE:
            raise ParameterError(
                f"ground_drag = {drag} N s/m with timestep {self.timestep} s and a total mass "
                f"of {self.total_mass:.4g} kg removes {rate:.3g} times the chassis velocity in "
                f"one physics step, more than {limits.MAX_DRAG_RATE:g} (rlmpc.limits "
                f"MAX_DRAG_RATE: MuJoCo diverges); lower ground_drag to at most "
                f"{limits.MAX_DRAG_RATE * self.total_mass / self.timestep:.3g} N s/m, or the "
                f"timestep")

    @property
    def total_mass(self) -> float:
        """Mass of the whole robot, kg: chassis, two wheels and the caster (1% of a wheel)."""
        return self.chassis_mass + (2.0 + _CASTER_MASS) * self.wheel_mass

    def wheel_kick(self, wheel_radius: float) -> float:
        """The angle (rad) the torque limit turns a free wheel of radius ``wheel_radius`` (m)
        in one physics step from rest, ``tau_max timestep^2 / I`` with I = 0.4 m r^2."""
        inertia = 0.4 * self.wheel_mass * wheel_radius * wheel_radius
        return self.torque_limit * self.timestep * self.timestep / inertia

    def check_wheel(self, wheel_radius: float) -> None:
        """A ParameterError if the torque limit kicks a wheel of this radius (m) more than
        :data:`rlmpc.limits.MAX_WHEEL_KICK` rad in one physics step (MuJoCo diverges)."""
        r = check_positive(wheel_radius, "wheel_radius", "m")
        kick = self.wheel_kick(r)
        if not kick <= limits.MAX_WHEEL_KICK:  # also catches inf (an r that underflows)
            highest = limits.MAX_WHEEL_KICK * self.torque_limit / kick
            raise ParameterError(
                f"torque_limit = {self.torque_limit} N m turns a wheel of {self.wheel_mass} kg "
                f"and radius {r} m by {kick:.3g} rad in one physics step of "
                f"{self.timestep} s, more than {limits.MAX_WHEEL_KICK:g} rad (rlmpc.limits "
                f"MAX_WHEEL_KICK: MuJoCo diverges); lower torque_limit to at most "
                f"{highest:.3g} N m, or the timestep, or raise wheel_mass")

    def substeps(self, ts: float) -> int:
        """Physics steps per sample Ts; a ParameterError unless timestep divides Ts and
        they are at most :data:`rlmpc.limits.MAX_PHYSICS_SUBSTEPS`."""
        count = round(ts / self.timestep)
        if count > limits.MAX_PHYSICS_SUBSTEPS:
            raise ParameterError(
                f"timestep {self.timestep} s makes {count:,} physics steps per sample of "
                f"ts = {ts} s, more than {limits.MAX_PHYSICS_SUBSTEPS:,} (rlmpc.limits "
                f"MAX_PHYSICS_SUBSTEPS: a sample would take about {count * _STEP_COST:.2g} s); "
                f"choose a timestep >= {ts / limits.MAX_PHYSICS_SUBSTEPS:.3g} s that divides ts")
        if count < 1 or abs(count * self.timestep - ts) > 1e-9 * ts:
            raise ParameterError(
                f"timestep {self.timestep} s does not divide the sampling time ts = {ts} s; "
                f"choose ts / k for a whole k, e.g. {ts / max(count, 1):.6g} s"
            )
        return count


def mujoco_robot_xml(wheel_radius: float, track_width: float, robot: MujocoRobot) -> str:
    """MJCF of the robot on a floor, for wheel radius r (m) and track width h (m).

    The chassis frame starts at (0, 0, r) with the wheel centres at (0, +-h/2, r), so the
    wheels touch the floor; bodies, joints and actuators are named ``chassis``,
    ``left``/``right`` (wheel joints and servos), ``drag_x``/``drag_y``.
    """
    r = check_positive(wheel_radius, "wheel_radius", "m")
    h = check_positive(track_width, "track_width", "m")
    caster_radius = _CASTER_RADIUS * r
    caster_x = -(r + 0.5 * h)  # behind the axle
    # Invariant: the chassis mass centre lies between axle and caster, so both carry load.
    chassis_x = 0.25 * caster_x
    half = (_CHASSIS_HALF[0] * (r + 0.5 * h), _CHASSIS_HALF[1] * h, _CHASSIS_HALF[2] * r)
    c = robot.ground_drag
    wheel = (
        '<geom type="sphere" size="{r}" mass="{m}" contype="1" conaffinity="0"/>'
    ).format(r=r, m=robot.wheel_mass)
    return f"""<mujoco model="rlmpc_differential_drive">
  <option timestep="{robot.timestep!r}" integrator="implicitfast" cone="elliptic"
          impratio="{robot.impratio!r}" solver="Newton" tolerance="1e-10"/>
  <worldbody>
    <geom name="floor" type="plane" size="0 0 1" friction="{robot.friction!r} 0 0"
          condim="3" priority="1" solref="{2.0 * robot.timestep!r} 1"
          contype="0" conaffinity="1"/>
    <body name="chassis" pos="0 0 {r!r}">
      <freejoint name="chassis"/>
      <geom name="chassis" type="box" pos="{chassis_x!r} 0 0"
            size="{half[0]!r} {half[1]!r} {half[2]!r}" mass="{robot.chassis_mass!r}"
            contype="0" conaffinity="0"/>
      <geom name="caster" type="sphere" size="{caster_radius!r}"
            pos="{caster_x!r} 0 {caster_radius - r!r}"
            mass="{_CASTER_MASS * robot.wheel_mass!r}"
            condim="1" priority="2" contype="1" conaffinity="0"/>
      <site name="drag" pos="0 0 0"/>
      <body name="left_wheel" pos="0 {0.5 * h!r} 0">
        <joint name="left" type="hinge" axis="0 1 0"/>
        {wheel}
      </body>
      <body name="right_wheel" pos="0 {-0.5 * h!r} 0">
        <joint name="right" type="hinge" axis="0 1 0"/>
        {wheel}
      </body>
    </body>
  </worldbody>
  <actuator>
    <velocity name="left" joint="left" kv="{robot.servo_gain!r}" forcelimited="true"
              forcerange="{-robot.torque_limit!r} {robot.torque_limit!r}"/>
    <velocity name="right" joint="right" kv="{robot.servo_gain!r}" forcelimited="true"
              forcerange="{-robot.torque_limit!r} {robot.torque_limit!r}"/>
    <general name="drag_x" site="drag" gear="1 0 0 0 0 0" gainprm="0" biastype="affine"
             biasprm="0 0 {-c!r}"/>
    <general name="drag_y" site="drag" gear="0 1 0 0 0 0" gainprm="0" biastype="affine"
             biasprm="0 0 {-c!r}"/>
  </actuator>
</mujoco>
"""


@contextlib.contextmanager
def _kept(mujoco: Any, messages: list[str]) -> Iterator[None]:
    """MuJoCo's warnings during the block go to ``messages``, not to stderr and
    MUJOCO_LOG.TXT; the previous warning handler (None: MuJoCo's own) is restored after."""
    previous = mujoco.get_mju_user_warning()
    mujoco.set_mju_user_warning(messages.append)
    try:
        yield
    finally:
        mujoco.set_mju_user_warning(previous)


def _one_line(text: str, limit: int = 2 * limits.SHOWN_CHARACTERS) -> str:
    """MuJoCo's message on one line of at most ``limit`` characters."""
    line = " ".join(str(text).split())
    return line if len(line) <= limit else line[:limit] + "..."


def _yaw(qpos: FloatArray) -> float:
    """Heading of the chassis x axis projected on the floor, from the free-joint quaternion."""
    w, x, y, z = qpos[3], qpos[4], qpos[5], qpos[6]
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


class MujocoPlant:
    """The robot of ``model`` (its r, h and reference) simulated in MuJoCo.

    ``step(k, wheel_speeds)`` sets the two servo targets to the total wheel speeds
    (rad/s), integrates ``model.ts`` seconds of physics and returns the tracking error
    against ``model.reference`` (a new array each call). ``pose`` is [x, y, theta] of the
    axle midpoint with theta continuous (unwrapped), as in NonlinearPlant.

    A step runs ``Ts / timestep`` physics steps inside MuJoCo (``mj_step`` with nstep), in
    chunks of at most :data:`CHUNK_DURATION` between which the heading is unwrapped and the
    contact-point displacements of the measured slip are accumulated; the MJCF is parsed
    once, at construction, where the robot is also let settle once under its weight to
    find its loaded height and pitch. A simulation that diverges (MuJoCo then resets it
    silently) raises ParameterError instead of continuing from the reset state.

    Attributes:
        model: the ErrorModel (robot geometry, reference, Ts).
        robot: the physical parameters.
        pose: [x, y, theta] of the axle midpoint, m and rad (a new array each step).
        error: the tracking error of the last reset or step.
        time: the simulated time since reset, s.
        xml: the MJCF the engine was built from.
        mj_model, mj_data: MuJoCo's MjModel and MjData (reused by every step).
    """

    derived_pose = False

    def __init__(self, model: ErrorModel, robot: MujocoRobot = MujocoRobot()) -> None:
        if not isinstance(robot, MujocoRobot):
            raise ParameterError(f"robot must be a MujocoRobot, got {type(robot).__name__}")
        mujoco = _mujoco()
        self.model = model
        self.robot = robot
        self._r = model.robot.wheel_radius
        self._h = model.robot.track_width
        substeps = robot.substeps(model.ts)
        robot.check_wheel(self._r)
        # Invariant: the chunks of one step add up to exactly `substeps` physics steps.
        chunks = max(1, math.ceil(substeps * robot.timestep / CHUNK_DURATION - 1e-9))
        base, extra = divmod(substeps, chunks)
        self._chunks = tuple(base + (i < extra) for i in range(chunks))
        self.xml = mujoco_robot_xml(self._r, self._h, robot)
        self._mujoco = mujoco
        self._messages: list[str] = []
        with _kept(mujoco, self._messages):
            try:
                self.mj_model = mujoco.MjModel.from_xml_string(self.xml)
                self.mj_data = mujoco.MjData(self.mj_model)
            except (ValueError, mujoco.FatalError) as e:
                raise ParameterError(
                    f"MuJoCo refused the robot (wheel_radius {self._r} m, track_width "
                    f"{self._h} m, masses {robot.chassis_mass} / {robot.wheel_mass} kg): "
                    f"{_one_line(e)}; choose a larger robot or heavier parts") from None
        self._step = mujoco.mj_step
        self._forward = mujoco.mj_forward
        self._reset_data = mujoco.mj_resetData
        joint = self.mj_model.joint
        self._wheel_qpos = (int(joint("left").qposadr[0]), int(joint("right").qposadr[0]))
        self._wheel_qvel = (int(joint("left").dofadr[0]), int(joint("right").dofadr[0]))
        self._bad_acceleration = self.mj_data.warning[int(mujoco.mjtWarning.mjWARN_BADQACC)]
        self._rest_height, self._rest_tilt = self._settle()
        self.pose = np.zeros(3)
        self.error = np.zeros(3)
        self.time = 0.0
        self._slips: list[tuple[float, float]] = []
        self._speeds: list[tuple[float, float]] = []

    def _settle(self) -> tuple[float, FloatArray]:
        """Height (m) and orientation quaternion of the chassis at rest under its weight."""
        data = self.mj_data
        with _kept(self._mujoco, self._messages):
            self._reset_data(self.mj_model, data)
            self._step(self.mj_model, data, round(SETTLE_TIME / self.robot.timestep))
        self._check_stable(SETTLE_TIME)
        tilt = data.qpos[3:7].copy()
        # Invariant: the robot is symmetric about its x-z plane, so at rest it only pitches.
        tilt[1] = tilt[3] = 0.0
        return float(data.qpos[2]), tilt / np.linalg.norm(tilt)

    def _check_stable(self, time: float) -> None:
        """Raise if MuJoCo warned (a NaN or huge acceleration: it then resets the robot
        silently; a full buffer) since the last check; the warnings are cleared."""
        messages, self._messages[:] = list(self._messages), []
        if messages or self._bad_acceleration.number > 0:
            robot = self.robot
            said = f" (MuJoCo: {_one_line(messages[0])})" if messages else ""
            raise ParameterError(
                f"the MuJoCo simulation diverged before t = {time:.4g} s{said} with timestep "
                f"{robot.timestep} s, servo_gain {robot.servo_gain} N m s/rad, torque_limit "
                f"{robot.torque_limit} N m and masses {robot.chassis_mass} / "
                f"{robot.wheel_mass} kg; reduce the timestep or the torque limit"
            )

    @property
    def measured_slip(self) -> FloatArray:
        """(steps, 2) measured slip [i_l, i_r] of each step since reset (NaN: wheel at rest)."""
        return np.array(self._slips, dtype=np.float64).reshape(-1, 2)

    @property
    def slip_record(self) -> FloatArray:
        """The robot's slip per step, as every plant names it: :attr:`measured_slip`."""
        return self.measured_slip

    @property
    def wheel_speed_record(self) -> FloatArray:
        """(steps, 2) actual wheel speeds [w_l, w_r], rad/s: each step's mean (rotation / Ts)."""
        return np.array(self._speeds, dtype=np.float64).reshape(-1, 2)

    def reset(self, initial_error: ArrayLike, rolling: bool = True) -> FloatArray:
        """Place the robot at the pose whose error is ``initial_error`` at t = 0, rolling
        (or at rest, ``rolling=False``).

        Rolling, the chassis gets the reference's body velocity (v_r along its heading, yaw
        rate omega_r) and each wheel the angular speed that rolls without slip at that
        motion, ``w = (v_r -+ omega_r h / 2) / r``; the servo targets are set to the same
        speeds. Returns the initial error (a new float64 array).
        """
        e0 = as_vector(initial_error, "initial error", 3)
        reference = self.model.reference
        pose = pose_from_error(reference.pose(0.0), e0)
        speeds, turn_rates = reference.velocities(0, 1)
        v, omega = (float(speeds[0]), float(turn_rates[0])) if rolling else (0.0, 0.0)
        wheels = (v - 0.5 * omega * self._h) / self._r, (v + 0.5 * omega * self._h) / self._r
        data = self.mj_data
        self._messages.clear()
        self._reset_data(self.mj_model, data)
        half = 0.5 * float(pose[2])
        yaw = np.array([math.cos(half), 0.0, 0.0, math.sin(half)])
        w1, x1, y1, z1 = yaw
        w2, x2, y2, z2 = self._rest_tilt
        data.qpos[:3] = pose[0], pose[1], self._rest_height
        data.qpos[3:7] = (w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
                          w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                          w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
                          w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2)
        data.qvel[:6] = v * math.cos(pose[2]), v * math.sin(pose[2]), 0.0, 0.0, 0.0, omega
        for address, speed in zip(self._wheel_qvel, wheels):
            data.qvel[address] = speed
        data.ctrl[:2] = wheels
        with _kept(self._mujoco, self._messages):
            self._forward(self.mj_model, data)
        self._check_stable(0.0)
        self.time = 0.0
        self.pose = pose
        self.error = e0
        self._slips, self._speeds = [], []
        return self.error

    def step(self, k: int, wheel_speeds: FloatArray) -> FloatArray:
        """The tracking error (a new array) after Ts seconds at servo targets ``wheel_speeds``."""
        model, data, qpos = self.mj_model, self.mj_data, self.mj_data.qpos
        left, right = self._wheel_qpos
        data.ctrl[0], data.ctrl[1] = wheel_speeds[0], wheel_speeds[1]
        x, y, theta = float(self.pose[0]), float(self.pose[1]), float(self.pose[2])
        phi_left, phi_right = float(qpos[left]), float(qpos[right])
        forward = turned = 0.0
        with _kept(self._mujoco, self._messages):
            for count in self._chunks:
                self._step(model, data, count)
                x_new, y_new = float(qpos[0]), float(qpos[1])
                # Invariant: |heading change| < pi over a chunk, so unwrapping is exact.
                turn = float(wrap_angle(_yaw(qpos) - theta))
                mid = theta + 0.5 * turn
                chord = (x_new - x) * math.cos(mid) + (y_new - y) * math.sin(mid)
                forward += chord / np.sinc(turn / (2.0 * np.pi))
                turned += turn
                x, y, theta = x_new, y_new, theta + turn
        ts = self.model.ts
        self._check_stable(self.time + ts)
        half_turn = 0.5 * self._h * turned
        rotation = (float(qpos[left]) - phi_left, float(qpos[right]) - phi_right)
        self._speeds.append((rotation[0] / ts, rotation[1] / ts))
        self._slips.append(tuple(  # type: ignore[arg-type]
            1.0 - ground / (self._r * turn_angle)
            if abs(turn_angle) >= SLIP_SPEED_FLOOR * ts else math.nan
            for ground, turn_angle in ((forward - half_turn, rotation[0]),
                                       (forward + half_turn, rotation[1]))))
        self.time += ts
        self.pose = np.array([x, y, theta])
        self.error = tracking_error(self.pose, self.model.reference.pose(self.time))
        return self.error
