"""MuJoCo plant: physical facts of the simulated robot, and a closed loop around it."""

import subprocess
import sys

import numpy as np
import pytest

mujoco = pytest.importorskip(
    "mujoco", reason='MuJoCo plant tests need the mujoco extra: pip install "rlmpc[mujoco]"'
)

from rlmpc import (  # noqa: E402
    LMPC,
    CircleReference,
    DependencyError,
    ErrorModel,
    NonlinearPlant,
    ParameterError,
    paper_problem,
    simulate,
)
from rlmpc.model.robot import arc_step  # noqa: E402
from rlmpc.robots.mujoco_robot import MujocoPlant, MujocoRobot, mujoco_robot_xml  # noqa: E402

R, H = 0.05, 0.15  # m, the paper's wheel radius and track width
PAPER_E0 = np.array([-0.10, -0.20, -0.20])
GRIP = MujocoRobot(friction=1.0, ground_drag=0.0)  # high friction, no drag


def _zero_slip_speeds(model):
    """Wheel speeds [w_l, w_r] that roll the reference's (v_r, omega_r) without slip."""
    v, omega = model.reference.speed, model.reference.turn_rate
    return np.array([(v - 0.5 * omega * H) / R, (v + 0.5 * omega * H) / R])


def _drive(plant, wheel_speeds, steps, e0=(0.0, 0.0, 0.0)):
    """(errors, poses) of ``steps`` steps at constant wheel speeds, from e0; rows k = 0..steps."""
    errors, poses = [plant.reset(e0)], [plant.pose]
    for k in range(steps):
        errors.append(plant.step(k, np.asarray(wheel_speeds, dtype=np.float64)))
        poses.append(plant.pose)
    return np.array(errors), np.array(poses)


def test_xml_loads_and_the_robot_rests_on_the_floor():
    robot = MujocoRobot()
    model = mujoco.MjModel.from_xml_string(mujoco_robot_xml(R, H, robot))
    data = mujoco.MjData(model)
    assert (model.nu, model.nv) == (4, 8)  # two wheel servos and two drag rows; 6 + 2 dofs
    assert model.opt.cone == mujoco.mjtCone.mjCONE_ELLIPTIC
    assert np.allclose(model.actuator_forcerange[:2], [[-0.3, 0.3], [-0.3, 0.3]])
    heights, drift = [], []
    for _ in range(round(1.0 / robot.timestep)):  # 1 s at rest, servos holding w = 0
        mujoco.mj_step(model, data)
        heights.append(data.qpos[2])
        drift.append(np.hypot(data.qpos[0], data.qpos[1]))
    # it stands on its wheels (centre height r less a contact penetration below 0.1 mm) ...
    assert R - 1e-4 < min(heights) <= max(heights) <= R + 1e-9
    assert np.ptp(heights[len(heights) // 2:]) < 1e-6  # ... settled in the first half second
    assert max(drift) < 1e-4  # m: and does not roll away
    assert np.max(np.abs(data.qvel)) < 1e-3


def test_high_friction_rolls_the_zero_slip_arc():
    model = paper_problem().model  # r = 0.05 m, h = 0.15 m, 3 m circle at 3 pi/16 m/s
    wheels = _zero_slip_speeds(model)  # about 12.08 and 11.49 rad/s
    plant = MujocoPlant(model, GRIP)
    _, poses = _drive(plant, wheels, 15)  # 3 s, 1.8 m of path
    v, omega = model.reference.speed, model.reference.turn_rate
    expected = np.array([arc_step(poses[0], v, omega, model.ts * k) for k in range(16)])
    # measured 3.9 mm and 4.7 mrad: the servos turn the wheels 0.0024 rad/s off their
    # targets, the speed error that makes the torque holding the chassis in the turn
    assert np.max(np.hypot(*(poses[:, :2] - expected[:, :2]).T)) < 0.01  # m
    assert np.max(np.abs(poses[:, 2] - expected[:, 2])) < 0.01  # rad
    measured = plant.wheel_speed_record
    assert np.allclose(measured, wheels, rtol=1e-3)
    # the arcs of the zero-slip robot at the wheel speeds measured match to a millimetre
    rolling = [poses[0]]
    for w_l, w_r in measured:
        rolling.append(arc_step(rolling[-1], R * (w_l + w_r) / 2, R * (w_r - w_l) / H, model.ts))
    assert np.max(np.abs(poses - np.array(rolling))) < 1e-3  # measured 0.5 mm
    slip = plant.measured_slip
    assert slip.shape == (15, 2)
    assert np.max(np.abs(slip)) < 2e-3  # measured 2e-4: the loaded wheels' penetration


def test_slip_is_positive_and_grows_as_friction_drops():
    # nearly straight (R = 300 m) so the initial yaw rate does not seed the spin-up of a
    # robot whose wheels both slide (see the module docstring)
    reference = CircleReference(radius=300.0, angular_rate=3.0 * np.pi / 16.0 / 300.0)
    model = ErrorModel(reference=reference, ts=0.2)
    wheels = _zero_slip_speeds(model)
    drag = 3.0  # N s/m: 1.8 N at v_r, more than mu m g for every mu below
    mean_slip = []
    for mu in (0.1, 0.05, 0.03):
        assert drag * reference.speed > mu * (1.0 + 2 * 0.1) * 9.81
        plant = MujocoPlant(model, MujocoRobot(friction=mu, ground_drag=drag))
        _drive(plant, wheels, 8)
        mean_slip.append(float(np.mean(plant.measured_slip[3:])))  # measured 0.45, 0.68, 0.77
    assert mean_slip[0] > 0.3
    assert np.all(np.diff(mean_slip) > 0.05)
    # without the drag the same floors are enough: the wheels roll
    plant = MujocoPlant(model, MujocoRobot(friction=0.03, ground_drag=0.0))
    _drive(plant, wheels, 8)
    assert np.max(np.abs(plant.measured_slip)) < 2e-3


def test_wheel_torque_stays_within_the_servo_forcerange():
    limit = 0.05  # N m
    model = paper_problem().model
    plant = MujocoPlant(model, MujocoRobot(torque_limit=limit))
    plant.reset([0.0, 0.0, 0.0])
    data = plant.mj_data
    data.ctrl[:2] = [20.0, -20.0]  # a hard turn on the spot: the servos saturate
    torques = []
    for _ in range(200):
        mujoco.mj_step(plant.mj_model, data)
        torques.append(data.actuator_force[:2].copy())
    torques = np.abs(np.array(torques))
    assert np.max(torques) <= limit * (1.0 + 1e-12)
    assert np.max(torques) >= limit * (1.0 - 1e-9)  # the limit was reached, so it bound


def test_two_plants_with_the_same_inputs_agree_exactly():
    model = paper_problem().model
    commands = np.random.default_rng(3).uniform(5.0, 18.0, size=(10, 2))
    runs = []
    for _ in range(2):
        plant = MujocoPlant(model, MujocoRobot(friction=0.1, ground_drag=1.0))
        errors = [plant.reset(PAPER_E0)] + [plant.step(k, w) for k, w in enumerate(commands)]
        runs.append((np.array(errors), plant.measured_slip, plant.wheel_speed_record))
    for first, second in zip(*runs):
        np.testing.assert_array_equal(first, second)


def test_step_returns_new_arrays_and_an_unwrapped_heading():
    model = paper_problem().model
    plant = MujocoPlant(model, GRIP)
    e0 = plant.reset(PAPER_E0)
    assert e0.dtype == np.float64 and e0.shape == (3,)
    np.testing.assert_allclose(e0, PAPER_E0, atol=1e-12)
    poses, errors = [plant.pose], [e0]
    for k in range(10):  # spin on the spot at about r * 12 / h = 4 rad/s: 8 rad in 2 s
        errors.append(plant.step(k, np.array([-6.0, 6.0])))
        poses.append(plant.pose)
    assert len({id(e) for e in errors}) == len(errors)
    assert len({id(p) for p in poses}) == len(poses)
    turn = np.diff(np.array(poses)[:, 2])
    assert np.all(turn > 0.5) and np.all(turn < np.pi)  # continuous, no 2 pi jumps
    assert poses[-1][2] - poses[0][2] > 2.0 * np.pi
    assert np.all(np.abs(np.array(errors)[:, 2]) <= np.pi)  # the error's angle is wrapped


def test_a_wheel_at_rest_has_no_slip():
    plant = MujocoPlant(paper_problem().model, GRIP)
    _drive(plant, [0.0, 0.0], 4)  # the first step brakes from rolling, then the wheels stop
    slip = plant.measured_slip
    assert np.all(np.isfinite(slip[0]))
    assert np.all(np.isnan(slip[-1]))
    assert np.max(np.abs(plant.wheel_speed_record[-1])) < 0.1


@pytest.mark.parametrize(
    "field, value",
    [("chassis_mass", -1.0), ("wheel_mass", 0.0), ("friction", 0.0), ("torque_limit", -0.3),
     ("servo_gain", float("nan")), ("timestep", 0.0), ("ground_drag", -0.5),
     ("impratio", 0.5)],
)
def test_bad_parameters_name_the_value(field, value):
    with pytest.raises(ParameterError, match=field) as raised:
        MujocoRobot(**{field: value})
    assert str(value) in str(raised.value)


def test_a_timestep_that_does_not_divide_ts_is_refused():
    with pytest.raises(ParameterError, match=r"timestep 0\.003 s does not divide .*0\.2"):
        MujocoPlant(paper_problem().model, MujocoRobot(timestep=0.003))


def test_a_diverging_simulation_is_refused_not_reset(tmp_path, monkeypatch):
    # MuJoCo resets a simulation whose accelerations blow up; the plant must not go on
    # from the reset state as if the robot had been teleported
    monkeypatch.chdir(tmp_path)  # MuJoCo would log its warning to ./MUJOCO_LOG.TXT
    # within every range, yet 0.6 N m throws a robot of 3 g about (measured to diverge)
    robot = MujocoRobot(chassis_mass=1e-3, wheel_mass=1e-3, timestep=0.0005, torque_limit=0.6)
    with pytest.raises(ParameterError, match="diverged .*MuJoCo: Nan, Inf.*timestep 0.0005 s"):
        model = paper_problem().model
        plant = MujocoPlant(model, robot)
        plant.reset(PAPER_E0)
        rng = np.random.default_rng(0)
        for k in range(15):
            plant.step(k, model.feedforward + rng.uniform(-5.0, 5.0, 2))
    assert list(tmp_path.iterdir()) == []


def test_missing_mujoco_is_a_dependency_error(monkeypatch):
    import rlmpc.robots.mujoco_robot as module

    monkeypatch.setitem(sys.modules, "mujoco", None)  # import mujoco now raises ImportError
    with pytest.raises(DependencyError, match=r'pip install "rlmpc\[mujoco\]"'):
        module.MujocoPlant(paper_problem().model)
    # and the module itself imports without it
    code = "import sys; sys.modules['mujoco'] = None; import rlmpc.robots.mujoco_robot"
    subprocess.run([sys.executable, "-c", code], check=True)


def test_lmpc_tracks_on_a_high_friction_floor():
    problem = paper_problem()
    plant = MujocoPlant(problem.model, GRIP)
    result = simulate(LMPC(problem), plant, problem, PAPER_E0, 160)
    assert np.all(np.isfinite(result.error)) and np.all(np.isfinite(result.pose))
    low, high = problem.wheel_speed_bounds
    assert np.all(result.wheel_speeds >= low) and np.all(result.wheel_speeds <= high)
    final = result.error[-1]
    # The model assumes slip 0.15 and the robot slips 0.0002, so the wheels move it 15 %
    # further than planned and the loop settles with e_x about -5.9 cm (no integral action).
    assert abs(final[0]) < 0.08 and abs(final[1]) < 0.01 and abs(final[2]) < 0.05
    # It is the offset of the kinematic robot with zero slip, to a few mm.
    kinematic = simulate(LMPC(problem), NonlinearPlant(problem.model, np.zeros((160, 2))),
                         problem, PAPER_E0, 160)
    assert np.max(np.abs(result.error[-20:] - kinematic.error[-20:])) < 0.005


def test_robust_lmpc_follows_a_figure_eight_on_the_physics_robot():
    import dataclasses

    from rlmpc import RobustLMPC, figure_eight_trajectory

    paper = paper_problem()
    eight = figure_eight_trajectory(6.0, 60.0, paper.model.ts)
    problem = dataclasses.replace(paper, model=dataclasses.replace(paper.model, reference=eight))
    steps = eight.steps
    result = simulate(RobustLMPC(problem), MujocoPlant(problem.model, GRIP), problem, PAPER_E0,
                      steps)
    low, high = problem.wheel_speed_bounds
    assert np.all(result.wheel_speeds >= low) and np.all(result.wheel_speeds <= high)
    assert result.violations == 0
    # the same offset as on the kinematic robot that does not slip (model slip 0.15)
    kinematic = simulate(RobustLMPC(problem), NonlinearPlant(problem.model, np.zeros((steps, 2))),
                         problem, PAPER_E0, steps)
    assert np.max(np.abs(result.error[-50:] - kinematic.error[-50:])) < 0.01
