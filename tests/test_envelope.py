"""The tube over a speed envelope: enclosure, invariance over the whole envelope, and the
paper's tube as the point envelope."""

import dataclasses

import numpy as np
import pytest

from rlmpc import paper_problem
from rlmpc.control.envelope import (
    SpeedEnvelope,
    centre_regulator,
    check_envelope_vertices,
    design_envelope_tube,
)
from rlmpc.control.lqr import LinearQuadraticRegulator
from rlmpc.control.robust import design_tube
from rlmpc.errors import EmptyTightenedSetError, ParameterError, SetComputationError
from rlmpc.model.error_model import ErrorModel
from rlmpc.model.interval_model import interval_enclosure
from rlmpc.sets.mrpi import minimal_rpi_approximation
from rlmpc.sets.tube import check_invariance

PROBLEM = paper_problem()
EIGHT = SpeedEnvelope((0.2, 0.45), (-0.15, 0.15))


def _centre_lqr(problem, envelope):
    return centre_regulator(problem, envelope)


def _random_velocities(envelope, count, seed):
    rng = np.random.default_rng(seed)
    inside = np.column_stack([rng.uniform(*envelope.speed, count),
                              rng.uniform(*envelope.turn_rate, count)])
    return np.vstack([envelope.vertices, inside])


@pytest.mark.parametrize("discretisation", ["euler", "zoh"])
def test_the_enclosure_holds_every_model_of_the_envelope(discretisation):
    model = dataclasses.replace(PROBLEM.model, discretisation=discretisation)
    enclosure = interval_enclosure(model, EIGHT)
    points = _random_velocities(EIGHT, 2000, 1)
    a, b = model.discrete_matrices(points[:, 0], points[:, 1])
    assert np.all(np.abs(a - enclosure.a_mid) <= enclosure.a_radius + 1e-15)
    assert np.all(np.abs(b - enclosure.b_mid) <= enclosure.b_radius + 1e-15)
    if discretisation == "euler":  # affine: the corners attain the bounds, B is constant
        corners, _ = model.discrete_matrices(EIGHT.vertices[:, 0], EIGHT.vertices[:, 1])
        assert np.allclose(corners.max(axis=0), enclosure.a_mid + enclosure.a_radius)
        assert np.all(enclosure.b_radius == 0.0)
    else:  # the ZOH padding is small against the spread itself
        assert np.max(enclosure.a_radius) < 0.1 and np.max(enclosure.b_radius) < 1e-3


@pytest.mark.parametrize("discretisation", ["euler", "zoh"])
def test_z_is_invariant_for_every_model_inside_the_envelope(discretisation):
    problem = dataclasses.replace(
        PROBLEM, model=dataclasses.replace(PROBLEM.model, discretisation=discretisation))
    lqr = _centre_lqr(problem, EIGHT)
    tube = design_envelope_tube(problem, EIGHT, lqr, 15, samples=1)
    assert tube.invariant and tube.vertex_margin <= 1e-9
    # the exhaustive facet check of A_K Z + D inside Z at models the design never saw
    points = _random_velocities(EIGHT, 40, 2)
    a, b = problem.model.discrete_matrices(points[:, 0], points[:, 1])
    for a_i, b_i in zip(a, b, strict=True):
        check = check_invariance(a_i + b_i @ tube.gain, tube.z, problem.disturbance)
        assert check.invariant, check
    # the spread box covers (A - A_mid) Z: compare with the exact support of each model
    identity = np.eye(3)
    for a_i, b_i in zip(a, b, strict=True):
        difference = a_i + b_i @ tube.gain - tube.closed_loop
        reach = tube.z.support(identity @ difference)
        assert np.all(reach <= tube.spread + 1e-12)


def test_a_point_envelope_gives_the_papers_tube():
    envelope = SpeedEnvelope((PROBLEM.model.reference.speed,) * 2,
                             (PROBLEM.model.reference.turn_rate,) * 2)
    lqr = LinearQuadraticRegulator(*PROBLEM.model.matrices, PROBLEM.q, PROBLEM.r)
    tube = design_envelope_tube(PROBLEM, envelope, lqr, 15, samples=1)
    paper = design_tube(PROBLEM, lqr, 15)
    assert tube.iterations == 1 and np.all(tube.spread == 0.0)
    assert np.array_equal(tube.z.generators, paper.z.generators)
    assert np.array_equal(tube.error_lower, paper.error_lower)
    np.testing.assert_allclose(PROBLEM.feedback_bounds[0] + tube.feedback_margin,
                               paper.feedback_lower[0], rtol=0, atol=1e-12)
    np.testing.assert_allclose(PROBLEM.feedback_bounds[1] - tube.feedback_margin,
                               paper.feedback_upper[0], rtol=0, atol=1e-12)


def test_the_vertex_certificate_fails_for_a_tube_invariant_at_one_vertex_only():
    model = PROBLEM.model
    slow, fast = (0.2, -0.3), (1.0, 0.3)
    a, b = model.discrete_matrices([slow[0]], [slow[1]])
    lqr = LinearQuadraticRegulator(a[0], b[0], PROBLEM.q, PROBLEM.r)
    a_k = a[0] + b[0] @ lqr.k
    z = minimal_rpi_approximation(a_k, PROBLEM.disturbance).set
    assert check_invariance(a_k, z, PROBLEM.disturbance).invariant
    envelope = SpeedEnvelope((slow[0], fast[0]), (slow[1], fast[1]))
    checks = check_envelope_vertices(lqr.k, z, PROBLEM.disturbance, model, envelope)
    by_vertex = {tuple(v): c for v, c in zip(envelope.vertices, checks, strict=True)}
    assert by_vertex[slow].invariant
    assert not all(c.invariant for c in checks)
    assert max(c.max_violation for c in checks) > 1e-6


def test_an_envelope_too_wide_for_one_tube_is_a_typed_error_naming_it():
    wide = SpeedEnvelope((0.05, 3.0), (-2.5, 2.5))
    with pytest.raises((EmptyTightenedSetError, SetComputationError)) as error:
        design_envelope_tube(PROBLEM, wide, _centre_lqr(PROBLEM, wide), 15, samples=1)
    message = str(error.value)
    assert "v_r in [0.05, 3]" in message and "slower" in message and "\n" not in message


@pytest.mark.parametrize("speed", [(0.0, 1.0), (-0.5, 0.5)])
def test_an_envelope_through_standstill_is_refused(speed):
    with pytest.raises(ParameterError, match="e_y"):
        SpeedEnvelope(speed, (-0.1, 0.1))


@pytest.mark.parametrize("bad", [(1.0,), (2.0, 1.0), (float("nan"), 1.0), "fast"])
def test_envelope_bounds_are_checked(bad):
    with pytest.raises(ParameterError):
        SpeedEnvelope(bad, (0.0, 0.1))


def test_the_envelope_of_a_constant_reference_is_a_point():
    envelope = SpeedEnvelope.of(PROBLEM.model.reference, 10)
    assert envelope.speed[0] == envelope.speed[1] == PROBLEM.model.reference.speed
    assert envelope.contains([PROBLEM.model.reference.speed], [PROBLEM.model.reference.turn_rate])
    assert not envelope.contains([0.1], [0.0])


def test_error_model_refuses_a_single_matrix_for_a_varying_reference():
    class Varying:
        ts, steps, is_constant = 0.2, 3, False

        @property
        def speed(self):
            raise ParameterError("varies")

        turn_rate = speed

        def pose(self, t):
            return np.zeros(3)

        def velocities(self, start, count):
            return np.linspace(0.2, 0.4, count), np.zeros(count)

    model = ErrorModel(reference=Varying(), discretisation="euler")
    assert model.time_varying
    with pytest.raises(ParameterError, match="matrices_along"):
        model.matrices  # noqa: B018 - the property raises
    a, b = model.matrices_along(0, 3)
    assert a.shape == (3, 3, 3) and np.allclose(a[:, 1, 2], 0.2 * np.linspace(0.2, 0.4, 3))


def test_the_closed_loop_enclosure_holds_every_closed_loop_and_is_tight_under_zoh():
    problem = paper_problem("zoh")
    enclosure = interval_enclosure(problem.model, EIGHT)
    gain = _centre_lqr(problem, EIGHT).k
    mid, radius = enclosure.closed_loop(gain)
    points = _random_velocities(EIGHT, 3000, 3)
    a, b = problem.model.discrete_matrices(points[:, 0], points[:, 1])
    closed = a + b @ gain
    assert np.all(np.abs(closed - mid) <= radius + 1e-15)
    # tight: the sampled spread reaches the radius up to the grid's padding
    spread = 0.5 * (closed.max(axis=0) - closed.min(axis=0))
    assert np.all(radius - spread <= 1e-3)
