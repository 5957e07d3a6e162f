"""The constants of the per-step mode machine as one typed value (``rlmpc_following_data``).

:class:`FollowingDesign` is, field for field, the C struct the device's mode machine reads
(``following.h``): the robot and its wheel limits, the speed envelope's lower speed (below
it a sample is a ramp sample), the untimed profile's speed cap, lowest speed and path
acceleration (the re-timing, :mod:`rlmpc.control.following_step`), the speed-scale law
(:class:`~rlmpc.control.time_scaling.SpeedScaleLaw`), the turn law
(:class:`~rlmpc.control.turn_law.TurnLaw`) and the low-speed mode's point-ahead law
(:mod:`rlmpc.control.low_speed_rule`; its speed cap is low_speed, its turn-rate cap
turn_rate). Its fields are declared once in the field
table (:mod:`rlmpc.control.layout`), which generates the struct (``rlmpc_fields.h``), the
native binding's parser and the export's initialiser.
"""


from __future__ import annotations

import dataclasses

from ..errors import ParameterError
from .layout import check_fields, integer, real
from .low_speed_rule import AHEAD, DONE, FLOOR_SPEED, GAIN, LEAD, MARGIN
from .point_ahead import PointAheadLaw
from .time_scaling import SpeedScaleLaw
from .turn_law import TURN_DONE, TURN_SETTLE, TurnLaw

__all__ = ["SLIP_SPEED", "FollowingDesign", "following_design"]

SLIP_SPEED = 0.05  # m/s: below this commanded rolling speed no delivered slip is estimated


@dataclasses.dataclass(frozen=True, eq=False)
class FollowingDesign:
    """The mode machine's constants (module docstring); every real finite, checked against
    the field table, and the ranges the machine needs checked here."""

    C_NAME = "rlmpc_following_data"

    ts: float = real("s, the sample time Ts")
    wheel_radius: float = real("m, r")
    track_width: float = real("m, h")
    slip_left: float = real("the nominal slip i_l of the feedforward")
    slip_right: float = real("the nominal slip i_r of the feedforward")
    wheel_lower: float = real("rad/s, the wheel bound w_min")
    wheel_upper: float = real("rad/s, the wheel bound w_max")
    wheel_step: float = real("rad/s per sample (Ts a_max); <= 0: none")
    guard_tolerance: float = real("rad/s a command may move without counting as clipped")
    stop_rate: float = real("rad/s^2, the stop ramp's wheel deceleration")
    low_speed: float = real("m/s, the envelope's v_low: slower samples are ramp samples")
    top_speed: float = real("m/s, the profile's speed cap v_hat")
    min_speed: float = real("m/s, the profile's v_min (the slowed cap's floor)")
    acceleration: float = real("m/s^2, the path acceleration a_path of the re-timing")
    sigma_min: float = real("the lowest speed scale")
    step_down: float = real("delta_down, the least a trigger lowers sigma by")
    step_up: float = real("delta_up, what calm_samples calm samples raise it by")
    margin: float = real("rho, the share of the measured speed a trigger lowers the cap to")
    calm_samples: int = integer("M, samples without a trigger before sigma is raised")
    hold_samples: int = integer("H, samples after a change before sigma is lowered again")
    release_samples: int = integer("W, calm samples in a row before a raise that did not "
                                   "hold is tried again")
    has_lag: int = integer("1: an along-track lag above lag triggers")
    lag: float = real("m, the lag bound (read where has_lag)")
    has_slip: int = integer("1: a delivered slip above slip triggers")
    slip: float = real("the delivered-slip bound (read where has_slip)")
    slip_speed: float = real("m/s: below this commanded rolling speed no slip is estimated")
    turn_rate: float = real("rad/s, the turn profile's largest turn rate")
    turn_acceleration: float = real("rad/s^2, its largest change of turn rate")
    heading_gain: float = real("1/s, k_theta")
    position_gain: float = real("1/s, k_x of the position hold")
    hold_speed: float = real("m/s, v_hold, the position hold's largest speed")
    turn_done: float = real("rad: a turn past its profile and this close is over")
    turn_settle: float = real("s: a turn this long past its profile is over")
    low_lead: float = real("m, b: the low-speed mode's steered point ahead of the axle")
    low_gain: float = real("1/s, k: the low-speed mode's point error decay rate")
    low_ahead: float = real("m: the low-speed reference at most this far beyond the robot")
    low_margin: float = real("rho: the share of the delivered speed the low-speed mode runs at")
    low_floor: float = real("m/s, v_floor: the slowest low-speed reference")
    low_done: float = real("m: at L, a robot this close along the path has arrived")

    def __post_init__(self) -> None:
        check_fields(self)
        positive = ("ts", "wheel_radius", "track_width", "stop_rate", "low_speed",
                    "top_speed", "min_speed", "acceleration", "sigma_min", "step_down",
                    "step_up", "margin", "slip_speed", "turn_rate", "turn_acceleration",
                    "heading_gain", "position_gain", "hold_speed", "turn_done", "turn_settle",
                    "low_lead", "low_gain", "low_ahead", "low_margin", "low_floor",
                    "low_done")
        for name in positive:
            if not getattr(self, name) > 0.0:
                raise ParameterError(f"FollowingDesign.{name} must be > 0, got "
                                     f"{getattr(self, name)!r}")
        for name in ("slip_left", "slip_right"):
            if not 0.0 <= getattr(self, name) < 1.0:
                raise ParameterError(f"FollowingDesign.{name} must lie in [0, 1), got "
                                     f"{getattr(self, name)!r}")
        if not self.wheel_lower < self.wheel_upper:
            raise ParameterError(f"FollowingDesign needs wheel_lower < wheel_upper, got "
                                 f"[{self.wheel_lower!r}, {self.wheel_upper!r}] rad/s")
        if not self.low_speed <= self.min_speed <= self.top_speed:
            raise ParameterError(
                f"FollowingDesign needs low_speed <= min_speed <= top_speed (the slowed "
                f"reference stays in the envelope), got {self.low_speed!r}, "
                f"{self.min_speed!r}, {self.top_speed!r} m/s")
        if not self.low_floor <= self.low_speed:
            raise ParameterError(
                f"FollowingDesign needs low_floor <= low_speed (the low-speed reference "
                f"stays below the envelope), got {self.low_floor!r} > {self.low_speed!r} m/s")
        for name in ("sigma_min", "step_down", "step_up", "margin", "low_margin"):
            if getattr(self, name) > 1.0:
                raise ParameterError(f"FollowingDesign.{name} must lie in (0, 1], got "
                                     f"{getattr(self, name)!r}")
        for name in ("calm_samples", "hold_samples", "release_samples"):
            if not 1 <= getattr(self, name) <= 10_000:
                raise ParameterError(f"FollowingDesign.{name} must lie in [1, 10000] samples,"
                                     f" got {getattr(self, name)!r}")
        for name in ("has_lag", "has_slip"):
            if getattr(self, name) not in (0, 1):
                raise ParameterError(f"FollowingDesign.{name} must be 0 or 1, got "
                                     f"{getattr(self, name)!r}")

    def speed_law(self) -> SpeedScaleLaw:
        """The speed-scale law these constants hold."""
        return SpeedScaleLaw(sigma_min=self.sigma_min, step_down=self.step_down,
                             step_up=self.step_up, calm_samples=self.calm_samples,
                             hold_samples=self.hold_samples, margin=self.margin,
                             release_samples=self.release_samples,
                             lag=self.lag if self.has_lag else None,
                             slip=self.slip if self.has_slip else None)

    def turn_law(self) -> TurnLaw:
        """The turn law these constants hold."""
        return TurnLaw(turn_rate=self.turn_rate, turn_acceleration=self.turn_acceleration,
                       heading_gain=self.heading_gain, position_gain=self.position_gain,
                       hold_speed=self.hold_speed)

    def point_ahead_law(self) -> PointAheadLaw:
        """The low-speed mode's law these constants hold (capped at v_low and turn_rate)."""
        return PointAheadLaw(lead=self.low_lead, gain=self.low_gain, max_speed=self.low_speed,
                             max_turn_rate=self.turn_rate)


def following_design(*, ts: float, wheel_radius: float, track_width: float,
                     nominal_slip: tuple[float, float], wheel_bounds: tuple[float, float],
                     wheel_step: float | None, stop_rate: float, low_speed: float,
                     top_speed: float, min_speed: float, acceleration: float,
                     speed_law: SpeedScaleLaw, turn_law: TurnLaw,
                     guard_tolerance: float = 1e-9, low_lead: float = LEAD,
                     low_gain: float = GAIN, low_ahead: float = AHEAD,
                     low_margin: float = MARGIN, low_floor: float = FLOOR_SPEED,
                     low_done: float = DONE) -> FollowingDesign:
    """A :class:`FollowingDesign` from the laws and limits it is made of (``wheel_step``
    None: no acceleration limit; the low-speed constants default to the host's)."""
    return FollowingDesign(
        ts=ts, wheel_radius=wheel_radius, track_width=track_width,
        slip_left=nominal_slip[0], slip_right=nominal_slip[1],
        wheel_lower=wheel_bounds[0], wheel_upper=wheel_bounds[1],
        wheel_step=-1.0 if wheel_step is None else wheel_step,
        guard_tolerance=guard_tolerance, stop_rate=stop_rate, low_speed=low_speed,
        top_speed=top_speed, min_speed=min_speed, acceleration=acceleration,
        sigma_min=speed_law.sigma_min, step_down=speed_law.step_down,
        step_up=speed_law.step_up, margin=speed_law.margin,
        calm_samples=speed_law.calm_samples, hold_samples=speed_law.hold_samples,
        release_samples=speed_law.release_samples,
        has_lag=int(speed_law.lag is not None),
        lag=0.0 if speed_law.lag is None else speed_law.lag,
        has_slip=int(speed_law.slip is not None),
        slip=0.0 if speed_law.slip is None else speed_law.slip, slip_speed=SLIP_SPEED,
        turn_rate=turn_law.turn_rate, turn_acceleration=turn_law.turn_acceleration,
        heading_gain=turn_law.heading_gain, position_gain=turn_law.position_gain,
        hold_speed=turn_law.hold_speed, turn_done=TURN_DONE, turn_settle=TURN_SETTLE,
        low_lead=low_lead, low_gain=low_gain, low_ahead=low_ahead, low_margin=low_margin,
        low_floor=low_floor, low_done=low_done)
