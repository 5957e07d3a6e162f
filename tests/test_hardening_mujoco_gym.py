"""Hostile MuJoCo keys and Gymnasium calls: each is refused with one typed rlmpc error.

MuJoCo: physical ranges and stability bounds checked before the model is built (in Python,
in scenario files and on the command line, where a refused start is one stderr line, exit 2,
within seconds, with nothing left behind: no output folder, no ``campaign.json``, no
``MUJOCO_LOG.TXT`` in the current directory), and MuJoCo's own warnings turned into rlmpc's.
Gymnasium: the environment's own errors, bare and through ``gymnasium.make``.
"""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

mujoco = pytest.importorskip(
    "mujoco", reason='MuJoCo tests need the mujoco extra: pip install "rlmpc[mujoco]"')

from rlmpc import (  # noqa: E402
    ControllerStateError,
    ParameterError,
    RobustLMPC,
    limits,  # noqa: E402
    paper_problem,
    simulate,
)
from rlmpc.errors import ScenarioError  # noqa: E402
from rlmpc.robots.mujoco_robot import MujocoPlant, MujocoRobot  # noqa: E402
from rlmpc.studies.scenario import load_scenario  # noqa: E402

PAPER_E0 = np.array([-0.10, -0.20, -0.20])
# Inside every range and bound, yet a 0.6 N m servo throws this 3 g robot about: MuJoCo
# diverges within 2 s of this drive (measured), the case only the run-time check catches.
DIVERGING = {"chassis_mass": 1e-3, "wheel_mass": 1e-3, "timestep": 0.0005, "torque_limit": 0.6}
CLI_SECONDS = 30.0  # the interpreter's start included; a refusal itself takes well under 1 s


# --- the MuJoCo robot in Python ---------------------------------------------------------


@pytest.mark.parametrize("fields, key, shown", [
    ({"chassis_mass": 1e-300, "wheel_mass": 1e-300}, "chassis_mass", "1e-300"),
    ({"wheel_mass": 1e-300}, "wheel_mass", "1e-300"),
    ({"chassis_mass": 1e5}, "chassis_mass", "100000.0"),
    ({"timestep": 1e-300}, "timestep", "1e-300"),
    ({"timestep": 1e-7}, "timestep", "1e-07"),
    ({"timestep": 0.1}, "timestep", "0.1"),
    ({"ground_drag": 1e6}, "ground_drag", "1000000.0"),
    ({"torque_limit": 1e6, "servo_gain": 1e6}, "torque_limit", "1000000.0"),
    ({"servo_gain": 1e7}, "servo_gain", "10000000.0"),
    ({"friction": 1e3}, "friction", "1000.0"),
    # in range alone, but the drag removes 167 times the chassis velocity per physics step
    ({"ground_drag": 1e5}, "ground_drag", "100000.0"),
], ids=["masses", "wheel_mass", "heavy", "timestep_1e-300", "timestep_1e-7", "timestep_0.1",
        "drag", "torque_and_gain", "gain", "friction", "drag_rate"])
def test_a_robot_out_of_its_physical_ranges_is_refused_when_made(fields, key, shown):
    start = time.perf_counter()
    with pytest.raises(ParameterError) as raised:
        MujocoRobot(**fields)
    message = str(raised.value)
    assert key in message and shown in message and "rlmpc.limits" in message
    assert "\n" not in message and len(message) < 400
    assert time.perf_counter() - start < 0.1  # before anything is built


def test_the_ranges_hold_their_ends():
    low = MujocoRobot(chassis_mass=limits.MIN_MASS, wheel_mass=limits.MAX_MASS,
                      timestep=limits.MIN_PHYSICS_TIMESTEP)
    assert low.wheel_mass == limits.MAX_MASS
    MujocoRobot(timestep=limits.MAX_PHYSICS_TIMESTEP, torque_limit=limits.MAX_TORQUE,
                servo_gain=limits.MAX_SERVO_GAIN, friction=limits.MAX_FRICTION)
    drag = limits.MAX_DRAG_RATE * MujocoRobot().total_mass / MujocoRobot().timestep
    assert MujocoRobot(ground_drag=drag).ground_drag == drag
    with pytest.raises(ParameterError, match="MAX_DRAG_RATE"):
        MujocoRobot(ground_drag=1.01 * drag)


def test_physics_steps_per_sample_are_bounded_before_the_model_is_built():
    robot = MujocoRobot(timestep=1e-5)
    assert robot.substeps(0.1) == limits.MAX_PHYSICS_SUBSTEPS  # the limit itself is allowed
    with pytest.raises(ParameterError) as raised:
        robot.substeps(0.2)
    message = str(raised.value)
    assert "timestep 1e-05 s" in message and "20,000 physics steps" in message
    assert "MAX_PHYSICS_SUBSTEPS" in message and ">= 2e-05 s" in message


def test_a_torque_that_kicks_the_wheel_is_refused_before_the_model_is_built(monkeypatch):
    built = []
    monkeypatch.setattr(mujoco.MjModel, "from_xml_string",
                        lambda xml: built.append(xml) or pytest.fail("model built"))
    robot = MujocoRobot(torque_limit=100.0, servo_gain=100.0)  # in range; 4 rad per step
    with pytest.raises(ParameterError) as raised:
        MujocoPlant(paper_problem().model, robot)
    message = str(raised.value)
    assert "torque_limit = 100.0 N m" in message and "MAX_WHEEL_KICK" in message
    assert "at most 12.5 N m" in message and built == []
    assert robot.wheel_kick(0.05) == pytest.approx(4.0)


def test_mujocos_warnings_become_a_parameter_error_and_reach_neither_stderr_nor_a_log(
        tmp_path, monkeypatch, capfd):
    monkeypatch.chdir(tmp_path)
    mine: list[str] = []
    mujoco.set_mju_user_warning(mine.append)  # a handler of the caller's is restored after
    try:
        model = paper_problem().model
        plant = MujocoPlant(model, MujocoRobot(**DIVERGING))
        plant.reset(PAPER_E0)
        rng = np.random.default_rng(0)
        with pytest.raises(ParameterError) as raised:
            for k in range(15):
                plant.step(k, model.feedforward + rng.uniform(-5.0, 5.0, 2))
        assert mujoco.get_mju_user_warning() is not None
        mujoco.get_mju_user_warning()("the caller's")
    finally:
        mujoco.set_mju_user_warning(None)
    assert mine == ["the caller's"]
    message = str(raised.value)
    assert "diverged" in message and "MuJoCo: Nan, Inf or huge value" in message
    assert "timestep 0.0005 s" in message and "torque_limit 0.6 N m" in message
    captured = capfd.readouterr()
    assert "WARNING" not in captured.err + captured.out
    assert list(tmp_path.iterdir()) == []  # no MUJOCO_LOG.TXT
    # the plant resets into a clean state: no stale warning refuses the next episode
    plant.reset(PAPER_E0)
    plant.step(0, model.feedforward)


def test_a_model_mujoco_refuses_to_compile_is_a_parameter_error(monkeypatch):
    def refuse(xml: str) -> None:
        raise ValueError("Error: mass and inertia of moving bodies must be larger than "
                         "mjMINVAL\nElement name 'chassis', id 1, line 8")

    monkeypatch.setattr(mujoco.MjModel, "from_xml_string", refuse)
    with pytest.raises(ParameterError) as raised:
        MujocoPlant(paper_problem().model)
    message = str(raised.value)
    assert message.startswith("MuJoCo refused the robot (wheel_radius 0.05 m")
    assert "mjMINVAL Element name 'chassis'" in message and "\n" not in message


@pytest.mark.parametrize("fields", [
    {"chassis_mass": 1e4, "wheel_mass": 1e3, "friction": 0.01, "ground_drag": 1e5,
     "torque_limit": limits.MAX_TORQUE, "servo_gain": limits.MAX_SERVO_GAIN},
    {"chassis_mass": 1e-2, "wheel_mass": 1e-2, "friction": limits.MAX_FRICTION,
     "torque_limit": 0.01, "timestep": limits.MAX_PHYSICS_TIMESTEP},
], ids=["ten_tonnes_on_ice", "twenty_grams_on_glue"])
def test_an_extreme_robot_inside_the_ranges_runs_and_its_commands_stay_in_the_limits(fields):
    problem = paper_problem()
    plant = MujocoPlant(problem.model, MujocoRobot(**fields))
    result = simulate(RobustLMPC(problem), plant, problem, PAPER_E0, 20)
    low, high = problem.wheel_speed_bounds
    assert np.isfinite(result.wheel_speeds).all() and np.isfinite(result.error).all()
    assert np.all(result.wheel_speeds >= low - 1e-9) and np.all(result.wheel_speeds <= high + 1e-9)


# --- scenario files and the command line ------------------------------------------------

TABLE = {
    "masses": ("chassis_mass = 1e-300\nwheel_mass = 1e-300\n", "mujoco.chassis_mass = 1e-300"),
    "timestep_1e-300": ("timestep = 1e-300\n", "mujoco.timestep = 1e-300"),
    "timestep_1e-7": ("timestep = 1e-7\n", "mujoco.timestep = 1e-07"),
    "drag": ("ground_drag = 1e6\n", "mujoco.ground_drag = 1000000.0"),
    "torque_and_gain": ("torque_limit = 1e6\nservo_gain = 1e6\n",
                        "mujoco.torque_limit = 1000000.0"),
    "gain": ("servo_gain = 1e7\n", "mujoco.servo_gain = 10000000.0"),
    "drag_rate": ("ground_drag = 1e5\n", "ground_drag = 100000.0 N s/m"),
}


def _scenario(folder: Path, mujoco_table: str, extra: str = "", steps: int = 10) -> Path:
    path = folder / "s.toml"
    path.write_text(f'[run]\nplant = "mujoco"\nsteps = {steps}\n{extra}[mujoco]\n{mujoco_table}')
    return path


@pytest.mark.parametrize("name", list(TABLE))
def test_a_scenario_file_names_the_key_and_the_value(tmp_path, name):
    table, expected = TABLE[name]
    with pytest.raises(ScenarioError) as raised:
        load_scenario(_scenario(tmp_path, table))
    assert str(raised.value).startswith(f"{tmp_path / 's.toml'}: ")
    assert expected in str(raised.value)


def test_a_grid_value_out_of_range_is_refused_when_loaded(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text('[run]\nplant = "mujoco"\n[campaign.grid]\nground_drag = [0.5, 1e5]\n')
    with pytest.raises(ScenarioError, match=r"grid point .*ground_drag.*100000.0 N s/m.*"
                                            r"MAX_DRAG_RATE"):
        load_scenario(path)


def test_too_many_physics_steps_per_sample_are_refused_when_loaded(tmp_path):
    with pytest.raises(ScenarioError, match=r"timestep 1e-05 s makes 100,000 physics steps"):
        load_scenario(_scenario(tmp_path, "timestep = 1e-5\n", "[model]\nts = 1.0\n"))


def _cli(folder: Path, *args: str) -> tuple[subprocess.CompletedProcess[str], float]:
    start = time.perf_counter()
    done = subprocess.run([sys.executable, "-m", "rlmpc", *args], check=False,
                          capture_output=True, text=True, timeout=120, cwd=folder)
    return done, time.perf_counter() - start


def _assert_refused(done: subprocess.CompletedProcess[str], seconds: float) -> str:
    lines = done.stderr.strip("\n").splitlines()
    assert done.returncode == 2, done.stderr
    assert len(lines) == 1 and lines[0].startswith("rlmpc: error: "), done.stderr
    assert "Traceback" not in done.stderr and "WARNING" not in done.stderr
    assert seconds < CLI_SECONDS
    return lines[0]


@pytest.mark.parametrize("command, name", [
    ("run", "masses"), ("run", "timestep_1e-300"), ("run", "timestep_1e-7"), ("run", "drag"),
    ("run", "torque_and_gain"), ("montecarlo", "drag"), ("montecarlo", "torque_and_gain"),
    ("montecarlo", "drag_rate"),
])
def test_the_command_line_refuses_in_one_line_and_leaves_nothing(tmp_path, command, name):
    table, expected = TABLE[name]
    _scenario(tmp_path, table)
    extra = ["--runs", "2"] if command == "montecarlo" else []
    done, seconds = _cli(tmp_path, command, "s.toml", "--out", "out", *extra)
    line = _assert_refused(done, seconds)
    assert expected in line
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.toml"]  # no out/, no MUJOCO_LOG


def test_a_run_that_diverges_is_one_line_and_leaves_nothing(tmp_path):
    # the controllers drive it smoothly: it diverges at 2.2 s (sample 12) of 40 (measured)
    _scenario(tmp_path, "".join(f"{key} = {value!r}\n" for key, value in DIVERGING.items()),
              steps=40)
    done, seconds = _cli(tmp_path, "run", "s.toml", "--out", "out")
    line = _assert_refused(done, seconds)
    assert "diverged" in line and "MuJoCo: Nan, Inf or huge value" in line
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.toml"]


# --- Gymnasium --------------------------------------------------------------------------

try:
    import gymnasium

    from rlmpc.gym import ENV_ID, SlipRobotEnv  # registers the id
except ImportError:  # the MuJoCo tests above still run
    gymnasium = None
needs_gym = pytest.mark.skipif(gymnasium is None, reason='pip install "rlmpc[gym]"')


@pytest.fixture(params=["bare", "make"])
def env(request):
    if gymnasium is None:
        pytest.skip('pip install "rlmpc[gym]"')
    made = SlipRobotEnv() if request.param == "bare" else gymnasium.make(ENV_ID)
    yield made
    made.close()


@needs_gym
def test_make_returns_the_environment_itself():
    made = gymnasium.make(ENV_ID)
    assert type(made) is SlipRobotEnv
    assert not made.spec.order_enforce and made.spec.disable_env_checker


def test_a_step_before_reset_is_a_controller_state_error(env):
    with pytest.raises(ControllerStateError, match=r"reset\(\) has not been called"):
        env.step(np.zeros(2))


@pytest.mark.parametrize("seed", [-1, 1.5, "abc", True, 2**64, np.float64(3.0)],
                         ids=["negative", "float", "text", "bool", "past_uint64", "numpy_float"])
def test_a_bad_seed_is_a_parameter_error(env, seed):
    with pytest.raises(ParameterError) as raised:
        env.reset(seed=seed)
    message = str(raised.value)
    assert message.startswith("seed must be None or an integer in [0, 2**64 - 1], got ")
    assert repr(seed) in message or str(seed) in message
    # the refusal changed nothing: a good reset and a step follow
    observation, _ = env.reset(seed=0)
    assert np.isfinite(env.step(np.zeros(2))[1]) and observation.shape == (5,)


def test_integer_seeds_of_every_kind_give_the_same_episode(env):
    first = env.reset(seed=7)[0]
    for seed in (np.int64(7), np.uint64(7)):
        np.testing.assert_array_equal(env.reset(seed=seed)[0], first)
    env.reset(seed=limits.MAX_SEED)


def test_a_step_after_the_end_is_a_controller_state_error(env):
    env.reset(seed=0)
    ended = False
    for _ in range(env.unwrapped.steps):
        _, _, terminated, truncated, _ = env.step(np.zeros(2))
        if terminated or truncated:
            ended = True
            break
    assert ended
    with pytest.raises(ControllerStateError, match="the episode is over"):
        env.step(np.zeros(2))


@needs_gym
def test_gymnasiums_wrappers_asked_for_raise_their_own_errors():
    # what the README says stays Gymnasium's: a wrapper the caller adds
    from gymnasium.wrappers import OrderEnforcing

    with pytest.raises(gymnasium.error.ResetNeeded):
        OrderEnforcing(SlipRobotEnv()).step(np.zeros(2))
    with pytest.raises(gymnasium.error.Error):
        gymnasium.make("rlmpc/NoSuchRobot-v0")
