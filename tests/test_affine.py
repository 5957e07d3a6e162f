"""The affine kernels of the controller step agree with NumPy, in both storage orders."""

import numpy as np
import pytest

from rlmpc import affine
from rlmpc.affine import affine_into_numpy, max_affine_numpy

KERNELS = [(affine_into_numpy, max_affine_numpy)]
if affine.NATIVE:
    KERNELS.append((affine.affine_into, affine.max_affine))


@pytest.mark.parametrize(("affine_into", "max_affine"), KERNELS)
@pytest.mark.parametrize("order", ["C", "F"])
def test_kernels_equal_the_stacked_product(affine_into, max_affine, order):
    rng = np.random.default_rng(3)
    for rows, sizes in [(1, (1,)), (7, (4, 3)), (154, (3,)), (150, (4, 3)), (600, (2, 3, 3))]:
        matrix = np.asarray(rng.normal(size=(rows, sum(sizes))), order=order)
        base = rng.normal(size=rows)
        vectors = [rng.normal(size=s) for s in sizes]
        expected = base + matrix @ np.concatenate(vectors)
        out = np.empty(rows)
        affine_into(out, matrix, base, *vectors)
        np.testing.assert_allclose(out, expected, rtol=1e-13, atol=1e-13)
        assert max_affine(matrix, base, *vectors) == pytest.approx(expected.max(), abs=1e-13)


@pytest.mark.parametrize(("affine_into", "max_affine"), KERNELS)
def test_a_nan_anywhere_makes_the_maximum_nan(affine_into, max_affine):
    matrix, base = np.eye(3), np.zeros(3)
    for where in range(3):
        x = np.array([-1.0, -2.0, -3.0])
        x[where] = np.nan
        assert np.isnan(max_affine(matrix, base, x))


@pytest.mark.skipif(not affine.NATIVE, reason="C kernels not built")
def test_native_kernels_reject_bad_buffers():
    matrix, base, x = np.ones((2, 3)), np.zeros(2), np.ones(3)
    with pytest.raises(ValueError, match="columns"):
        affine.max_affine(matrix, base, np.ones(2))
    with pytest.raises(ValueError, match="rows"):
        affine.max_affine(matrix, np.zeros(3), x)
    with pytest.raises(TypeError, match="float64"):
        affine.max_affine(matrix.astype(np.float32), base, x)
    with pytest.raises(TypeError, match="contiguous"):
        affine.max_affine(matrix, base, np.ones(6)[::2])
    with pytest.raises(TypeError, match="writable"):
        read_only = np.zeros(2)
        read_only.flags.writeable = False
        affine.affine_into(read_only, matrix, base, x)


@pytest.mark.parametrize("dim", [1, 2, 3, 4])
@pytest.mark.parametrize("count", [1, 7, 13])
def test_max_products_equal_numpy(dim, count):
    rng = np.random.default_rng(dim * 100 + count)
    directions = np.ascontiguousarray(rng.normal(size=(dim, 50)))
    points = rng.normal(size=(count, dim))
    expected = np.max(points @ directions, axis=1)
    expected_absolute = np.max(np.abs(points @ directions), axis=1)
    for kernel in {affine.max_products_into, affine.max_products_into_numpy}:
        out = np.empty(count)
        kernel(out, points, directions)
        np.testing.assert_allclose(out, expected, rtol=1e-13, atol=1e-13)
        kernel(out, points, directions, True)
        np.testing.assert_allclose(out, expected_absolute, rtol=1e-13, atol=1e-13)
    points[count // 2, dim - 1] = np.nan
    out = np.empty(count)
    affine.max_products_into(out, points, directions)
    assert np.isnan(out[count // 2]) and np.isfinite(np.delete(out, count // 2)).all()


def test_the_numpy_fallback_controls_exactly_like_the_c_kernels():
    """Without the extension (no compiler at install) the package falls back to NumPy; the
    controller's commands must not change."""
    import json
    import subprocess
    import sys

    script = (
        "import sys, json; sys.modules['rlmpc._native.affine'] = None\n"
        "import numpy as np, rlmpc, rlmpc.affine\n"
        "assert not rlmpc.affine.NATIVE\n"
        "p = rlmpc.paper_problem(); c = rlmpc.RobustLMPC(p)\n"
        "plant = rlmpc.LinearPlant(p.model, rlmpc.draw_disturbances(p.disturbance, 30, 7))\n"
        "r = rlmpc.simulate(c, plant, p, [-0.1, -0.2, -0.2], 30, tube=(c.tube.z, None))\n"
        "print(json.dumps([r.wheel_speeds.tolist(), r.tube_gauge.tolist()]))\n"
    )
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          check=True, timeout=120)
    wheels, gauge = (np.array(v) for v in json.loads(done.stdout))
    from rlmpc import LinearPlant, RobustLMPC, draw_disturbances, paper_problem, simulate

    p = paper_problem()
    c = RobustLMPC(p)
    plant = LinearPlant(p.model, draw_disturbances(p.disturbance, 30, 7))
    r = simulate(c, plant, p, [-0.1, -0.2, -0.2], 30, tube=(c.tube.z, None))
    np.testing.assert_allclose(wheels, r.wheel_speeds, rtol=0, atol=1e-10)
    np.testing.assert_allclose(gauge, r.tube_gauge, rtol=1e-12, atol=1e-14)


GUARDS = [(affine.limit_command_numpy, affine.max_abs_difference_numpy)]
if affine.NATIVE:
    GUARDS.append((affine.limit_command, affine.max_abs_difference))


@pytest.mark.parametrize(("limit_command", "max_abs_difference"), GUARDS)
def test_command_guard_clips_into_the_box_and_the_step_and_counts(limit_command,
                                                                  max_abs_difference):
    rng = np.random.default_rng(11)
    lower, upper = np.array([-20.0, -20.0]), np.array([20.0, 20.0])
    for step in (np.array([np.inf, np.inf]), np.array([2.0, 0.5])):
        for _ in range(300):
            out = rng.normal(0.0, 30.0, 7)
            previous = rng.uniform(-20.0, 20.0, 2)
            low = np.maximum(lower, previous - step)
            high = np.minimum(upper, previous + step)
            expected = np.clip(out[:2], low, high)
            moved = int(np.sum(np.abs(expected - out[:2]) > 1e-9))
            before = out.copy()
            assert limit_command(out, lower, upper, previous, step, 1e-9) == moved
            np.testing.assert_array_equal(out[:2], expected)
            np.testing.assert_array_equal(previous, expected)
            np.testing.assert_array_equal(out[2:], before[2:])
    out, previous = np.array([1.0, np.inf, 0.0]), np.array([3.0, 4.0])
    assert limit_command(out, lower, upper, previous, np.full(2, np.inf), 1e-9) == -1
    np.testing.assert_array_equal(previous, [3.0, 4.0])  # nothing changed
    directions = rng.normal(size=(50, 3))
    x, y = rng.normal(size=3), rng.normal(size=3)
    assert max_abs_difference(directions, x, y) == pytest.approx(
        np.max(np.abs(directions @ (x - y))), rel=1e-14)
    assert np.isnan(max_abs_difference(directions, np.array([np.nan, 0.0, 0.0]), y))
