"""Time scaling: the speed scale sigma(k) of a path's reference, lowered when the robot
cannot keep up and raised back when it can.

The reference's progress is a state. With the untimed path's nominal profile v(s) (speed
cap v_hat) and the scale sigma(k) in [sigma_min, 1], the slowed reference follows the
profile of the same path with the speed cap

.. math:: \\bar v_\\sigma = \\max(\\sigma\\, \\hat v,\\ v_{min}), \\qquad
          v_\\sigma(s) = \\min(v(s), \\bar v_\\sigma),

re-timed from its current progress and speed within the wheel band and both acceleration
limits (:func:`~rlmpc.model.paths.time_geometry`); its progress advances by
``s(k+1) = s(k) + Ts v_sigma``, i.e. the nominal profile's time by
``sigma_eff(k) Ts`` with ``sigma_eff = v_sigma / v`` in [sigma, 1]. Since
``v_min <= v_sigma <= v``, the slowed reference stays inside the envelope the tube is
designed for whenever the nominal one does: the tube and its certificate are the same.

**The law** (:class:`SpeedScale`). Each tube-mode step reports a trigger

.. math:: b(k) = [\\,e(k) - \\bar e(k) \\notin Z\\,] \\lor [\\text{the guard clipped } w(k)]
          \\lor [\\,e_x(k) > \\ell\\,] \\lor [\\,\\hat\\imath(k) > \\imath_b\\,],

the tube left (the robust controller re-anchored), the command saturated, (with a lag
bound ell, for controllers without a tube) the robot more than ell behind its reference,
or (with a slip bound i_b) the slip the floor delivered over the last sample, measured
from odometry against the command sent (:func:`~rlmpc.ros.scaling.delivered_slip`),
beyond i_b: traction running out before the tube is left.
With c(k) the samples since sigma last changed,

.. math::

    \\sigma(k+1) = \\begin{cases}
      \\mathrm{clip}(\\min(\\sigma(k) - \\delta_\\downarrow,\\ \\rho\\, v_m(k) / \\hat v),
                    \\sigma_{min}, 1) & b(k) \\wedge c(k) \\ge H \\\\
      \\max(\\sigma(k),\\ \\min(\\bar\\sigma(k),\\ \\sigma(k) + \\delta_\\uparrow)) &
                    \\neg b \\text{ over the last } M \\text{ samples} \\wedge c(k) \\ge M \\\\
      \\sigma(k) & \\text{otherwise,}
    \\end{cases}

with v_m(k) the robot's measured speed over the last sample (what the floor delivers) and
rho < 1 a margin: lowered at once to what the floor delivers, raised back by small steps
after M calm samples, never changed again within H samples of a change (the re-timed
reference needs that long to take effect).

**Raised back no higher than what failed.** The ceiling sigma_bar(k) (1 at the start)
remembers what the floor could not hold. With r(k) = 1 when sigma's last change was a
raise or it has not changed yet (the start at 1 counts as a raise), q(k) the calm samples
in a row up to k and clip to [sigma_min, 1],

.. math::

    \\bar\\sigma(k+1) = \\begin{cases}
      \\min(\\bar\\sigma'(k),\\ \\mathrm{clip}(v_m(k) / \\hat v)) & b(k) \\wedge c(k) \\ge H \\\\
      \\bar\\sigma'(k) & b(k) \\wedge c(k) < H \\\\
      1 & \\neg b(k) \\wedge q(k) \\ge W \\\\
      \\bar\\sigma(k) & \\text{otherwise,}
    \\end{cases} \\qquad
    \\bar\\sigma'(k) = \\begin{cases}
      \\max(\\sigma(k) - \\delta_\\uparrow,\\ \\sigma_{min}) & r(k) \\\\
      \\bar\\sigma(k) & \\text{otherwise:}
    \\end{cases}

a trigger that lowers sigma caps raising back at the speed share the floor delivered when
it failed (without the margin rho: raising back may recover the margin, never ask for more
than was delivered), and a trigger that follows a raise marks the raised level sigma(k) as
one the floor cannot hold: raising back stops a step below it. Both hold until W calm
samples in a row have passed (the release window: then the floor may have changed, and the
law tries again; a new drive starts at sigma_bar = 1).
Invariant (the property the tests check): once a trigger at sigma(k) = s follows a raise,
sigma(j) <= s for every j > k until W calm samples in a row have passed, and a raise never
goes past sigma_bar (the max keeps a scale already above the ceiling where it is: the
ceiling never lowers sigma by itself; only a trigger does).

**It never triggers on the model.** On the error model with d in D the robust tube holds,
``e(k) - e_bar(k)`` stays in Z (the certificate), and with every solve optimal the guard
never clips (:mod:`rlmpc.control.controller`): b(k) = 0 for all k, sigma stays 1 and the
reference, the commands and every figure are those without time scaling, to the last
digit (the law only reads the steps). The lag bound ell and the slip bound i_b are off in
:class:`SpeedScaleLaw` by default: they are the triggers the certificate does not rule out
(the path tracker sets i_b from the robot's own slip interval on a robot plant,
:func:`~rlmpc.ros.scaling.robot_slip_bound`, never on the error model: on the error model the
additive d moves the robot along its path by up to d_1 a sample, 0.075 m/s of apparent
slip with the paper's D, beyond any useful i_b at low speed).
"""

from __future__ import annotations

from dataclasses import dataclass

from .._checks import check_finite_scalar, check_positive, show
from ..errors import ParameterError

__all__ = ["DEFAULT_LAW", "SpeedScale", "SpeedScaleLaw", "rejoin_point", "slip_delivered"]


@dataclass(frozen=True)
class SpeedScaleLaw:
    """The constants of the law (module docstring).

    Attributes:
        sigma_min: the lowest scale, in (0, 1].
        step_down: delta_down, the least a trigger lowers sigma by.
        step_up: delta_up, what M calm samples raise it by.
        calm_samples: M, samples without a trigger before sigma is raised.
        hold_samples: H, samples after a change before sigma is lowered again.
        margin: rho in (0, 1], the share of the measured speed a trigger lowers the cap to.
        release_samples: W, calm samples in a row after which a raise that did not hold
            may be tried again (the ceiling sigma_bar back to 1).
        lag: ell in m (an along-track lag that triggers), or None (off).
        slip: i_b in (0, 1) (a delivered slip that triggers), or None (off).
    """

    sigma_min: float = 0.3
    step_down: float = 0.1
    step_up: float = 0.05
    calm_samples: int = 15
    hold_samples: int = 2
    margin: float = 0.85
    release_samples: int = 150
    lag: float | None = None
    slip: float | None = None

    def __post_init__(self) -> None:
        for name in ("sigma_min", "step_down", "step_up", "margin"):
            value = check_positive(getattr(self, name), name)
            if value > 1.0:
                raise ParameterError(f"{name} must lie in (0, 1], got {value}")
            object.__setattr__(self, name, value)
        for name in ("calm_samples", "hold_samples", "release_samples"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or not 1 <= value <= 10_000:
                raise ParameterError(f"{name} must be an integer in [1, 10000] samples, got "
                                     f"{show(value)}")
        if self.lag is not None:
            object.__setattr__(self, "lag", check_positive(self.lag, "lag", "m"))
        if self.slip is not None:
            value = check_positive(self.slip, "slip")
            if not value < 1.0:
                raise ParameterError(f"slip must lie in (0, 1) (a wheel slip), got {value}")
            object.__setattr__(self, "slip", value)


DEFAULT_LAW = SpeedScaleLaw()  # the law a PathTracker uses unless told otherwise


class SpeedScale:
    """sigma(k) by the law (module docstring); :meth:`update` once per tube-mode step.

    Attributes:
        sigma: the current scale.
        ceiling: sigma_bar, the highest scale a raise may reach (module docstring).
        law: its constants.
        triggers: how many steps triggered; changes: how many times sigma changed.
    """

    def __init__(self, law: SpeedScaleLaw | None = None) -> None:
        if law is not None and not isinstance(law, SpeedScaleLaw):
            raise ParameterError(f"law must be a SpeedScaleLaw, got {show(law)}")
        self.law = law or SpeedScaleLaw()
        self.sigma = 1.0
        self.triggers = 0
        self.changes = 0
        self._since_change = self.law.hold_samples  # the first trigger may act at once
        self._calm = 0
        self.ceiling = 1.0
        self._raised = True  # sigma's last change was a raise (the start counts as one, to 1)

    def update(self, left_tube: bool, saturated: bool, lag: float, measured: float,
               cap: float, slip: float | None = None) -> bool:
        """Advance by one step: the step left the tube, the guard clipped, the along-track
        lag e_x (m), the robot's measured speed, the nominal speed cap v_hat (m/s) and the
        delivered slip (None: not measured). Returns whether sigma changed."""
        law = self.law
        lag = check_finite_scalar(lag, "lag")
        measured = check_finite_scalar(measured, "measured speed")
        cap = check_positive(cap, "cap", "m/s")
        slipped = slip is not None and law.slip is not None and check_finite_scalar(
            slip, "slip") > law.slip
        trigger = bool(left_tube) or bool(saturated) or slipped or (
            law.lag is not None and lag > law.lag)
        self._since_change += 1
        self._calm = 0 if trigger else self._calm + 1
        sigma = self.sigma
        if trigger:
            self.triggers += 1
            if self._raised:  # the raise did not hold: never again up to it (for a while)
                self.ceiling = max(sigma - law.step_up, law.sigma_min)
                if self._since_change >= law.hold_samples:  # nor past what was delivered
                    held = max(min(max(measured, 0.0) / cap, 1.0), law.sigma_min)
                    self.ceiling = min(self.ceiling, held)
            if self._since_change >= law.hold_samples:
                delivered = law.margin * max(measured, 0.0) / cap
                sigma = min(max(min(sigma - law.step_down, delivered), law.sigma_min), 1.0)
        else:
            if self._calm >= law.release_samples:
                self.ceiling = 1.0
            if self._calm >= law.calm_samples and self._since_change >= law.calm_samples:
                sigma = max(sigma, min(self.ceiling, sigma + law.step_up))
        if sigma == self.sigma:
            return False
        self._raised = sigma > self.sigma
        self.sigma, self._since_change = sigma, 0
        self.changes += 1
        return True


def slip_delivered(measured: float, sent: tuple[float, float], wheel_radius: float,
                   floor: float) -> float | None:
    """The slip the floor delivered over a sample: ``1 - v_m / (r (w_l + w_r) / 2)`` from
    the measured speed v_m (m/s) and the wheel speeds ``sent`` over that sample (rad/s);
    None below the commanded rolling speed ``floor`` (m/s). A wheel that cannot reach its
    command counts as slip: what matters is what the command delivers."""
    rolling = 0.5 * wheel_radius * float(sent[0] + sent[1])
    if rolling < floor:
        return None
    return 1.0 - measured / rolling


def rejoin_point(progress: float, measured: float, speed: float, ts: float
                 ) -> tuple[float, float]:
    """(s_k m, v_k m/s) where a re-timed reference starts: the robot's ``progress`` one
    sample ahead at its ``measured`` speed, at most the reference's ``speed`` at the next
    sample, ``s_k = s_r + Ts v_m``, ``v_k = min(v_m, v_ref)`` (v_m, v_ref taken >= 0): the
    lag the robot built up is dropped, not chased. Invariant: 0 <= v_k <= max(v_ref, 0)."""
    v = max(float(measured), 0.0)
    return progress + ts * v, min(v, max(float(speed), 0.0))
