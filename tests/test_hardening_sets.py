"""Set computations against independent re-computation: the envelope tube for a D that is
not centred at 0 (certificate by an LP of scipy's, tightening by hand), and set sizes bounded
before the sets are built."""

from __future__ import annotations

import itertools
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import linprog

from rlmpc import limits
from rlmpc.cli import main
from rlmpc.control.envelope import (
    EnvelopeTube,
    centre_regulator,
    check_envelope_vertices,
    design_envelope_tube,
)
from rlmpc.errors import RlmpcError, SetComputationError
from rlmpc.model.problem import TrackingProblem
from rlmpc.model.reference import SpeedEnvelope
from rlmpc.sets import mrpi as mrpi_module
from rlmpc.sets import zonotope as zonotope_module
from rlmpc.sets.zonotope import Zonotope
from rlmpc.studies import build
from rlmpc.studies.experiment import build_controller
from rlmpc.studies.scenario import load_scenario, paper_scenario

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
NON_CENTRED_D = Zonotope.box([-0.005, 0.0, -0.015], [0.025, 0.0, 0.015])
TOLERANCE = 1e-9


def _figure_eight(disturbance: Zonotope) -> tuple[TrackingProblem, SpeedEnvelope, int, float]:
    scenario = load_scenario(EXAMPLES / "figure_eight_linear.toml")
    problem = replace(build.problem(scenario), disturbance=disturbance)
    reference = problem.model.reference
    envelope = problem.envelope or SpeedEnvelope.of(reference, reference.steps
                                                    + scenario.horizon)
    return problem, envelope, scenario.horizon, scenario.epsilon


def _design(disturbance: Zonotope) -> tuple[TrackingProblem, SpeedEnvelope, EnvelopeTube]:
    problem, envelope, horizon, epsilon = _figure_eight(disturbance)
    lqr = centre_regulator(problem, envelope)
    return problem, envelope, design_envelope_tube(problem, envelope, lqr, horizon, epsilon)


def _lp_gauge(z: Zonotope, point: np.ndarray) -> float:
    """min lambda s.t. point - c = G xi, |xi_i| <= lambda: the gauge of point in Z, by LP."""
    p = z.order
    cost = np.zeros(p + 1)
    cost[-1] = 1.0
    equality = np.hstack([z.generators, np.zeros((z.dim, 1))])
    bounds = np.hstack([np.eye(p), -np.ones((p, 1))])  # xi - lambda <= 0, -xi - lambda <= 0
    result = linprog(cost, A_ub=np.vstack([bounds, np.hstack([-np.eye(p), -np.ones((p, 1))])]),
                     b_ub=np.zeros(2 * p), A_eq=equality, b_eq=point - z.center,
                     bounds=[(None, None)] * p + [(0.0, None)], method="highs")
    assert result.status == 0, result.message
    return float(result.x[-1])


def _lp_support_point(closed_loop: np.ndarray, z: Zonotope, d: Zonotope,
                      direction: np.ndarray) -> np.ndarray:
    """argmax f^T x over x = A_K (c_Z + G_Z xi) + c_D + G_D eta, |xi|, |eta| <= 1, by LP."""
    mapped = closed_loop @ z.generators
    stacked = np.hstack([mapped, d.generators])
    result = linprog(-(direction @ stacked), bounds=[(-1.0, 1.0)] * stacked.shape[1],
                     method="highs")
    assert result.status == 0, result.message
    return closed_loop @ z.center + d.center + stacked @ result.x


def _worst_gauge(problem: TrackingProblem, envelope: SpeedEnvelope, tube: EnvelopeTube,
                 candidates: int = 6) -> float:
    """The largest gauge in Z of a point of A_K Z + D over the envelope's vertices.

    A_K Z + D leaves Z iff its support point along some facet normal f of Z lies outside
    (h_{A_K Z + D}(f) > h_Z(f) there). The facet normals are only the directions searched:
    for each vertex, the points of A_K Z + D furthest along them are found by LP, the
    ``candidates`` furthest past their facet are kept, and their gauge is an LP as well."""
    z, d = tube.z, problem.disturbance
    normals, offsets = z.facets()
    vertices = envelope.vertices
    a, b = problem.model.discrete_matrices(vertices[:, 0], vertices[:, 1])
    worst = 0.0
    for i in range(vertices.shape[0]):
        closed_loop = a[i] + b[i] @ tube.gain
        # the vertex of A_K Z + D along each normal, by hand (signs of the generators' images)
        images = normals @ np.hstack([closed_loop @ z.generators, d.generators])
        reach = normals @ (closed_loop @ z.center + d.center) + np.abs(images).sum(axis=1)
        for j in np.argsort(offsets - reach)[:candidates]:  # least room first
            point = _lp_support_point(closed_loop, z, d, normals[j])
            worst = max(worst, _lp_gauge(z, point))
    return worst


@pytest.fixture(scope="module")
def non_centred() -> tuple[TrackingProblem, SpeedEnvelope, EnvelopeTube]:
    return _design(NON_CENTRED_D)


def test_the_case_is_not_centred(non_centred: tuple) -> None:
    _, _, tube = non_centred
    assert abs(tube.z.center[0]) > 1e-2  # Z's centre moves with D's (0.01 m in e_x)
    centre_term = tube.gain @ tube.z.center
    assert np.all(np.abs(centre_term) > 0.1)  # K c_Z moves U - K Z by more than 0.1 rad/s


def test_the_certificate_holds_and_an_lp_agrees(non_centred: tuple) -> None:
    problem, envelope, tube = non_centred
    assert tube.invariant
    assert tube.vertex_margin <= TOLERANCE
    assert _worst_gauge(problem, envelope, tube) <= 1.0 + 1e-7  # the LP's tolerance


def test_the_lp_finds_the_violation_when_the_centre_is_dropped(non_centred: tuple) -> None:
    """The check can fail: Z shifted back to the origin (as if c_Z were 0) is not invariant."""
    problem, envelope, tube = non_centred
    dropped = Zonotope(np.zeros(3), tube.z.generators)
    shifted = replace(tube, rpi=replace(tube.rpi, set=dropped))
    assert _worst_gauge(problem, envelope, shifted) > 1.01
    checks = check_envelope_vertices(tube.gain, dropped, problem.disturbance, problem.model,
                                     envelope)
    assert max(check.max_violation for check in checks) > 1e-3


def test_the_tightened_input_bounds_use_both_signs(non_centred: tuple) -> None:
    problem, _, tube = non_centred
    z, gain = tube.z, tube.gain
    lower, upper = problem.feedback_bounds_along(0, 5)
    tight_lower, tight_upper = tube.feedback_bounds(problem, 0, 5)
    for wheel in range(gain.shape[0]):
        row = gain[wheel]
        # h_KZ(+-e_l) = +-K_l c_Z + ||G_Z^T K_l^T||_1, by hand
        spread = float(np.abs(row @ z.generators).sum())
        below, above = -row @ z.center + spread, row @ z.center + spread
        np.testing.assert_allclose(tight_lower[:, wheel], lower[:, wheel] + below, rtol=0,
                                   atol=1e-12)
        np.testing.assert_allclose(tight_upper[:, wheel], upper[:, wheel] - above, rtol=0,
                                   atol=1e-12)
        assert abs(above - below) > 0.2  # the two sides differ: one margin would be wrong
        # the single margin kept for callers is the larger: U shrunk by it lies in U - K Z
        assert tube.feedback_margin[wheel] == pytest.approx(max(above, below), abs=1e-12)


def test_a_centred_d_keeps_one_margin() -> None:
    problem, _, tube = _design(Zonotope.box([-0.015, 0.0, -0.015], [0.015, 0.0, 0.015]))
    assert np.max(np.abs(tube.z.center)) < 1e-12
    np.testing.assert_allclose(tube.feedback_lower_margin, tube.feedback_upper_margin,
                               rtol=0, atol=1e-12)
    assert tube.invariant


def test_a_failed_vertex_check_is_an_error(monkeypatch: pytest.MonkeyPatch) -> None:
    """The design never returns invariant = True with a vertex that fails."""
    import rlmpc.control.envelope as envelope_module

    real = envelope_module.check_envelope_vertices

    def failing(*args: object, **kwargs: object) -> tuple:
        checks = real(*args, **kwargs)
        return (replace(checks[0], invariant=False, max_violation=1.26e-3), *checks[1:])

    monkeypatch.setattr(envelope_module, "check_envelope_vertices", failing)
    with pytest.raises(SetComputationError, match=r"vertex .* by 0\.00126"):
        _design(NON_CENTRED_D)


def test_invariant_reads_the_vertex_checks(non_centred: tuple) -> None:
    _, _, tube = non_centred
    failed = replace(tube, vertex_checks=(replace(tube.vertex_checks[0], invariant=False,
                                                  max_violation=1e-3), *tube.vertex_checks[1:]))
    assert not failed.invariant and failed.vertex_margin > 0.0


def test_every_shifted_box_is_certified_or_refused() -> None:
    """D shifted along e_x and e_theta: each design is certified (vertex margin <= tol) or a
    typed error; none is accepted with a violation."""
    outcomes = []
    for shift_x, shift_theta in itertools.product((-0.01, 0.01), (-0.01, 0.01)):
        box = Zonotope.box([-0.015 + shift_x, 0.0, -0.015 + shift_theta],
                           [0.015 + shift_x, 0.0, 0.015 + shift_theta])
        try:
            _, _, tube = _design(box)
        except RlmpcError as error:
            outcomes.append(type(error).__name__)
            continue
        assert tube.invariant and tube.vertex_margin <= TOLERANCE
        outcomes.append("certified")
    assert "certified" in outcomes


# ------------------------------------------------------------- set sizes bounded before built


TINY = "[reference]\nradius=1e-9"  # a circle of 1e-9 m: A_K barely stable, s = 939


def test_the_limits_estimate_is_the_count_it_claims() -> None:
    from math import comb

    assert limits.facet_bytes(3, 2817) == 8 * 2 * comb(2817, 2) * (3 + 2817)
    assert limits.facet_bytes(2, 10) == 8 * 2 * 10 * 12
    assert limits.facet_bytes(3, limits.MAX_ZONOTOPE_GENERATORS) <= limits.MAX_MATRIX_BYTES


def test_a_degenerate_scenario_is_refused_before_its_tube_set_is_built(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    path = tmp_path / "tiny.toml"
    path.write_text(TINY)
    assert path.stat().st_size == 23
    scenario = load_scenario(path)
    built: list[int] = []
    real = mrpi_module.Zonotope

    def counted(center: object, generators: np.ndarray) -> Zonotope:
        built.append(np.shape(generators)[1])
        assert np.shape(generators)[1] <= limits.MAX_ZONOTOPE_GENERATORS, "built a huge Z"
        return real(center, generators)

    monkeypatch.setattr(mrpi_module, "Zonotope", counted)
    with pytest.raises(SetComputationError) as caught:
        build_controller("robust_lmpc", build.problem(scenario), build.experiment_config(scenario))
    message = str(caught.value)
    assert "\n" not in message and len(message) <= 600, message
    for part in ("2,817 generators", "s = 939", "MAX_ZONOTOPE_GENERATORS", "179 GB"):
        assert part in message, (part, message)
    assert built == [3]  # only the inflated D' (3 generators): refused before Z was made


def test_a_degenerate_scenario_on_the_command_line(tmp_path: Path,
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "tiny.toml"
    path.write_text(TINY)
    out = tmp_path / "out"
    assert main(["run", str(path), "--out", str(out)]) == 2
    captured = capsys.readouterr()
    lines = captured.err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("rlmpc: error: "), captured.err[:1000]
    assert "MAX_ZONOTOPE_GENERATORS" in lines[0], lines[0]
    assert captured.out == "" and not out.exists()


@pytest.mark.parametrize(("dimension", "generators"), [(3, 600), (4, 200), (3, 2817)])
def test_a_facet_form_past_the_memory_limit_is_refused_before_enumeration(
        monkeypatch: pytest.MonkeyPatch, dimension: int, generators: int) -> None:
    rng = np.random.default_rng(0)
    z = Zonotope(np.zeros(dimension), rng.normal(size=(dimension, generators)))

    def refuse(*_: object, **__: object) -> None:
        raise AssertionError("enumerated facets past the limit")

    monkeypatch.setattr(zonotope_module.np, "cross", refuse)
    monkeypatch.setattr(zonotope_module, "combinations", refuse)
    with pytest.raises(SetComputationError) as caught:
        z.facets()
    message = str(caught.value)
    estimate = limits.format_bytes(limits.facet_bytes(dimension, generators))
    assert f"{generators:,} generators" in message and estimate in message, message
    assert "MAX_MATRIX_BYTES" in message, message


def test_the_finest_epsilon_still_builds_the_papers_tube() -> None:
    scenario = replace(paper_scenario(), epsilon=limits.MIN_EPSILON)
    controller = build_controller("robust_lmpc", build.problem(scenario),
                                  build.experiment_config(scenario))
    assert controller.tube.z.order <= limits.MAX_ZONOTOPE_GENERATORS
    assert controller.tube.check.invariant
