"""The Gymnasium environment: the API checker, the spaces, the reward as the stage cost,
seeded episodes as campaigns draw them, and robust LMPC's return as a policy."""

import dataclasses
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

gymnasium = pytest.importorskip(
    "gymnasium", reason='the Gymnasium environment needs the gym extra: pip install "rlmpc[gym]"')

from gymnasium.utils.env_checker import check_env

import rlmpc.gym
from rlmpc import (
    ControllerStateError,
    LinearPlant,
    ParameterError,
    RobustLMPC,
    ShapeError,
    load_scenario,
    paper_scenario,
    simulate,
)
from rlmpc.gym import ControllerPolicy, SlipRobotEnv, evaluate
from rlmpc.studies import build
from rlmpc.studies.campaign_spec import initial_error, run_seed
from rlmpc.studies.experiment import build_controller, draw_realisation, make_plant

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
PAPER = paper_scenario()
EIGHT = dataclasses.replace(load_scenario(EXAMPLES / "figure_eight.toml"), steps=40)
# The checker's advice that does not apply here: the action is a wheel-speed correction in
# rad/s (not normalised), the tracking error has no bound, and the render modes of an
# environment made without gymnasium.make are tested below.
EXPECTED_ADVICE = ("symmetric and normalized space", "infinity", "not having a spec")


def _zero(observation):
    return np.zeros(2)


def _run(env, seed, actions):
    """(observations, rewards, infos) of one episode of ``actions`` from reset(seed)."""
    observation, info = env.reset(seed=seed)
    observations, rewards, infos = [observation], [], [info]
    for action in actions:
        observation, reward, terminated, truncated, info = env.step(action)
        observations.append(observation)
        rewards.append(reward)
        infos.append(info)
        if terminated or truncated:
            break
    return np.array(observations), np.array(rewards), infos


def _tracking(env, seed, name="lmpc"):
    """(observations, rewards, infos) of one episode of an rlmpc controller from reset(seed)."""
    policy = ControllerPolicy(build_controller(name, env.problem, env.config))
    observation, info = env.reset(seed=seed)
    policy.reset(observation, info)
    observations, rewards, infos = [observation], [], [info]
    terminated = truncated = False
    while not (terminated or truncated):
        observation, reward, terminated, truncated, info = env.step(policy(observation))
        observations.append(observation)
        rewards.append(reward)
        infos.append(info)
    assert not terminated
    return np.array(observations), np.array(rewards), infos


@pytest.fixture(scope="module")
def paper_env():
    return SlipRobotEnv(PAPER)


@pytest.fixture(scope="module")
def eight_env():
    return SlipRobotEnv(EIGHT, nominal_state=True)


# --- the API ------------------------------------------------------------------------


@pytest.mark.parametrize("scenario, nominal_state, render_mode", [
    (PAPER, False, "rgb_array"), (EIGHT, True, None)], ids=["paper", "figure_eight"])
def test_the_environment_passes_gymnasiums_checker(scenario, nominal_state, render_mode):
    env = SlipRobotEnv(scenario, nominal_state=nominal_state, render_mode=render_mode)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env)
    unexpected = [str(w.message) for w in caught
                  if not any(advice in str(w.message) for advice in EXPECTED_ADVICE)]
    assert unexpected == []


def test_import_registers_the_id_once_and_make_builds_the_papers_scenario():
    import importlib

    spec = gymnasium.registry[rlmpc.gym.ENV_ID]
    importlib.reload(rlmpc.gym)
    assert gymnasium.registry[rlmpc.gym.ENV_ID] is spec
    assert spec.entry_point == "rlmpc.gym.env:SlipRobotEnv"
    env = gymnasium.make("rlmpc/SlipRobot-v0")
    observation, info = env.reset(seed=0)
    assert env.unwrapped.scenario == PAPER
    assert "run" not in info and info["realisation_seed"].dtype == np.uint64
    np.testing.assert_array_equal(observation[:3], PAPER.initial_error)
    assert info["sample"] == 0 and env.spec.max_episode_steps is None


def test_a_vector_environment_batches_the_episodes():
    envs = gymnasium.make_vec("rlmpc/SlipRobot-v0", num_envs=2, vectorization_mode="sync")
    observations, infos = envs.reset(seed=0)
    assert observations.shape == (2, 5) and infos["realisation_seed"].dtype == np.uint64
    ended = np.zeros(2, dtype=bool)
    for _ in range(build.run_steps(PAPER) + 1):  # a finished episode resets on the next step
        observations, rewards, terminated, truncated, infos = envs.step(np.zeros((2, 2)))
        ended |= terminated | truncated
    assert ended.all() and np.all(np.isfinite(rewards)) and observations.shape == (2, 5)
    envs.close()


@pytest.mark.parametrize("name, point", [("figure_eight.toml", None), ("random_start.yaml", 1)])
def test_a_scenario_file_is_loaded_by_path_at_its_grid_point(name, point):
    env = gymnasium.make("rlmpc/SlipRobot-v0", scenario=str(EXAMPLES / name), grid_point=point)
    scenario = load_scenario(EXAMPLES / name)
    expected = scenario if point is None else scenario.at(scenario.grid_points()[point])
    assert env.unwrapped.scenario == expected


def test_import_rlmpc_does_not_import_gymnasium_and_rlmpc_gym_names_the_extra():
    script = (
        "import sys\n"
        "import rlmpc\n"
        "print('gymnasium' in sys.modules)\n"
        "sys.modules['gymnasium'] = None\n"
        "try:\n"
        "    import rlmpc.gym\n"
        "except rlmpc.DependencyError as e:\n"
        "    print(e)\n")
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                         check=True).stdout.splitlines()
    assert out[0] == "False"
    assert 'pip install "rlmpc[gym]"' in out[1]


# --- the spaces and the reward --------------------------------------------------------


@pytest.mark.parametrize("fixture", ["paper_env", "eight_env"])
def test_every_action_in_the_space_keeps_both_wheels_within_their_limits(fixture, request):
    env = request.getfixturevalue(fixture)
    problem = env.problem
    feedforward = problem.model.feedforward_along(0, env.steps)
    w_min, w_max = problem.wheel_speed_bounds
    space = env.action_space
    # The box's corners at every sample: within the limits, and the box is the largest such.
    assert np.all(feedforward + space.low >= w_min - 1e-12)
    assert np.all(feedforward + space.high <= w_max + 1e-12)
    np.testing.assert_allclose(np.min(feedforward + space.low, axis=0), w_min, atol=1e-12)
    np.testing.assert_allclose(np.max(feedforward + space.high, axis=0), w_max, atol=1e-12)
    env.action_space.seed(3)
    _, _, infos = _run(env, 0, [env.action_space.sample() for _ in range(env.steps)])
    wheels = np.array([info["wheel_speeds"] for info in infos[1:]])
    assert np.all((wheels >= w_min - 1e-12) & (wheels <= w_max + 1e-12))


@pytest.mark.parametrize("fixture", ["paper_env", "eight_env"])
def test_the_reward_is_minus_the_stage_cost_of_the_true_error_and_the_action(fixture, request):
    env = request.getfixturevalue(fixture)
    _, rewards, infos = _tracking(env, 1)
    assert len(rewards) == env.steps
    q, r = env.problem.q, env.problem.r
    for k, reward in enumerate(rewards):
        e, u = infos[k]["true_error"], infos[k + 1]["wheel_speeds"] - infos[k + 1]["feedforward"]
        np.testing.assert_allclose(u, infos[k + 1]["feedback"], rtol=0, atol=1e-12)
        assert reward == pytest.approx(-(e @ q @ e + u @ r @ u), rel=1e-12)
        assert infos[k + 1]["stage_cost"] == -reward
        np.testing.assert_array_equal(infos[k + 1]["feedforward"],
                                      env.problem.model.feedforward_along(k, 1)[0])


def test_the_observation_holds_the_measured_error_and_the_samples_velocities(eight_env):
    observations, _, infos = _tracking(eight_env, 2)
    speeds, turn_rates = eight_env.problem.model.reference.velocities(0, EIGHT.steps + 1)
    np.testing.assert_array_equal(observations[:, 3], speeds)
    np.testing.assert_array_equal(observations[:, 4], turn_rates)
    # no measurement noise here: the measured error is the true one
    np.testing.assert_array_equal(observations[:, :3], [info["true_error"] for info in infos])


def test_the_nominal_state_is_the_disturbance_free_model_under_the_actions():
    env = SlipRobotEnv(dataclasses.replace(PAPER, steps=30), nominal_state=True)
    observations, _, infos = _tracking(env, 4)
    calm = LinearPlant(env.problem.model, np.zeros((30, 3)))
    nominal = [calm.reset(observations[0, :3]).copy()]
    for k, info in enumerate(infos[1:]):
        nominal.append(calm.step(k, info["wheel_speeds"]))
    np.testing.assert_allclose(observations[:, 5:], nominal, rtol=0, atol=1e-12)
    # on the linear plant e - e_bar is the response to the disturbances alone
    d = draw_realisation(env.config, env.problem, infos[0]["realisation_seed"])
    a = env.problem.model.matrices[0]
    response = np.zeros(3)
    for k in range(30):
        response = a @ response + d[k]
    np.testing.assert_allclose(observations[-1, :3] - observations[-1, 5:], response, atol=1e-12)


# --- seeding ---------------------------------------------------------------------------


def test_a_seed_gives_one_episode_and_other_seeds_other_slips():
    env = SlipRobotEnv(dataclasses.replace(EIGHT, steps=20))
    first, rewards, infos = _tracking(env, 11)
    again, rewards_again, infos_again = _tracking(env, 11)
    _, _, infos_other = _tracking(env, 12)
    np.testing.assert_array_equal(first, again)
    np.testing.assert_array_equal(rewards, rewards_again)
    slips = np.array([info["plant_slip"] for info in infos[1:]])
    np.testing.assert_array_equal(slips, [info["plant_slip"] for info in infos_again[1:]])
    assert not np.any(slips == np.array([info["plant_slip"] for info in infos_other[1:]]))
    # the slips are the realisation drawn for the episode's seed, as run_experiment draws it
    drawn = draw_realisation(env.config, env.problem, infos[0]["realisation_seed"])
    np.testing.assert_array_equal(slips, drawn[:20])
    assert np.all(np.abs(slips - np.asarray(EIGHT.nominal_slip)) <= EIGHT.slip_spread)


def test_a_run_option_gives_a_campaigns_run_and_a_seeded_reset_draws_e0_in_the_box():
    scenario = load_scenario(EXAMPLES / "random_start.yaml")
    scenario = scenario.at(scenario.grid_points()[0])
    env = SlipRobotEnv(scenario)
    for j in (0, 7):
        observation, info = env.reset(options={"run": j})
        assert info["run"] == j
        assert info["realisation_seed"] == run_seed(scenario.campaign_seed, j)
        np.testing.assert_array_equal(observation[:3],
                                      initial_error(scenario, scenario.campaign_seed, j))
    starts = np.array([env.reset(seed=s)[0][:3] for s in range(20)])
    assert np.all((starts >= scenario.initial_error_low) & (starts <= scenario.initial_error_high))
    assert len({tuple(e) for e in starts}) == 20
    given = [0.05, -0.1, 0.2]
    observation, _ = env.reset(seed=3, options={"initial_error": given})
    np.testing.assert_array_equal(observation[:3], given)


# --- robust LMPC as a policy ------------------------------------------------------------


def test_robust_lmpcs_return_is_its_simulated_cost_and_beats_the_feedforward(paper_env):
    """On the paper's linear plant (d in D) the tube keeps every episode in E."""
    assert PAPER.plant == "linear"
    problem, config = paper_env.problem, paper_env.config
    controller = build_controller("robust_lmpc", problem, config)
    assert isinstance(controller, RobustLMPC)
    seeds = range(20)
    robust = evaluate(paper_env, ControllerPolicy(controller), seeds)
    zero = evaluate(paper_env, _zero, seeds)
    lmpc = evaluate(paper_env, ControllerPolicy(build_controller("lmpc", problem, config)), seeds)
    assert not robust.terminated.any()
    assert np.all(robust.lengths == build.run_steps(PAPER))
    for seed, episode_return in zip(seeds, robust.returns, strict=True):
        _, info = paper_env.reset(seed=seed)
        s = info["realisation_seed"]
        plant = make_plant(config, problem, draw_realisation(config, problem, s), s)
        run = simulate(controller, plant, problem, info["true_error"], build.run_steps(PAPER))
        e, u = run.error[:-1], run.feedback
        cost = np.einsum("ki,ij,kj->", e, problem.q, e) + np.einsum("ki,ij,kj->", u, problem.r, u)
        assert episode_return == pytest.approx(-cost, rel=1e-9)
    assert robust.mean_return > zero.mean_return
    print(f"\nrobust LMPC return over 20 seeds: mean {robust.mean_return:.2f}, "
          f"min {robust.returns.min():.2f}, max {robust.returns.max():.2f}; "
          f"LMPC: mean {lmpc.mean_return:.2f}, min {lmpc.returns.min():.2f}, max "
          f"{lmpc.returns.max():.2f}; zero correction: mean {zero.mean_return:.2f} "
          f"({int(zero.terminated.sum())} of 20 terminated)")


def test_a_policy_reset_mid_trajectory_takes_over_at_the_episodes_sample(eight_env):
    controller = build_controller("lmpc", eight_env.problem, eight_env.config)
    policy = ControllerPolicy(controller)
    observation, info = eight_env.reset(seed=0)
    for _ in range(5):
        observation, _, _, _, info = eight_env.step(np.zeros(2))
    policy.reset(observation, info)
    assert controller.sample == 5
    action = policy(observation)
    assert action.dtype == np.float64 and action in eight_env.action_space
    eight_env.step(action)
    with pytest.raises(ParameterError, match="reset"):
        ControllerPolicy(object())


# --- off the model -----------------------------------------------------------------------


def test_the_mujoco_robot_is_built_once_and_noise_is_seeded_as_make_plant_seeds_it():
    pytest.importorskip("mujoco")
    scenario = dataclasses.replace(PAPER, plant="mujoco", steps=3,
                                   measurement_noise=(0.01, 0.01, 0.01))
    env = SlipRobotEnv(scenario)
    first, _, infos = _run(env, 5, np.zeros((3, 2)))
    engine = env.plant.plant
    again, _, _ = _run(env, 5, np.zeros((3, 2)))
    assert env.plant.plant is engine
    np.testing.assert_array_equal(first, again)
    s = infos[0]["realisation_seed"]
    plant = make_plant(env.config, env.problem, draw_realisation(env.config, env.problem, s), s)
    np.testing.assert_array_equal(first[0, :3], plant.reset(scenario.initial_error))
    np.testing.assert_array_equal(first[1, :3], plant.step(0, infos[1]["wheel_speeds"]))
    assert np.all(np.isfinite(infos[1]["plant_slip"]))


# --- rendering ---------------------------------------------------------------------------


def test_rgb_array_frames_show_the_robot_moving():
    env = SlipRobotEnv(PAPER, render_mode="rgb_array")
    env.reset(seed=0)
    before = env.render()
    for _ in range(10):
        env.step(np.zeros(2))
    after = env.render()
    assert before.dtype == np.uint8 and before.shape == (320, 320, 3)
    assert after.shape == before.shape and np.any(after != before)
    assert SlipRobotEnv(PAPER).render() is None


# --- bad input ---------------------------------------------------------------------------


@pytest.mark.parametrize("arguments, match", [
    ({"scenario": 42}, "scenario must be a Scenario"),
    ({"scenario": "missing.ini"}, "unknown scenario file type"),
    ({"scenario": load_scenario(EXAMPLES / "nonlinear_slip.toml")}, "grid_point = 0..1"),
    ({"scenario": load_scenario(EXAMPLES / "nonlinear_slip.toml"), "grid_point": 2},
     r"grid_point must be an integer in \[0, 2\)"),
    ({"scenario": dataclasses.replace(PAPER, initial_error=(0.6, 0.0, 0.0))}, "outside E"),
    ({"scenario": dataclasses.replace(EIGHT, steps=10_000)}, "reference ends"),
    ({"nominal_state": "yes"}, "nominal_state must be True or False"),
    ({"render_mode": "human"}, "render_mode must be None or 'rgb_array'"),
])
def test_a_bad_argument_is_refused_in_one_line(arguments, match):
    with pytest.raises(ParameterError, match=match) as caught:
        SlipRobotEnv(**arguments)
    assert "\n" not in str(caught.value)


@pytest.mark.parametrize("options, error, match", [
    ({"initial_error": [0.1, 0.2]}, ShapeError, "3 numbers"),
    ({"initial_error": "zero"}, ShapeError, "3 numbers"),
    ({"initial_error": [0.1, np.nan, 0.0]}, ParameterError, "finite"),
    ({"initial_error": [0.1, 0.0, 0.7]}, ParameterError, "outside E"),
    ({"run": -1}, ParameterError, "run"),
    ({"run": True}, ParameterError, "run"),
    ({"intial_error": [0.0, 0.0, 0.0]}, ParameterError, "unknown reset option"),
])
def test_a_bad_reset_option_is_refused_in_one_line(paper_env, options, error, match):
    with pytest.raises(error, match=match) as caught:
        paper_env.reset(seed=0, options=options)
    assert "\n" not in str(caught.value)


@pytest.mark.parametrize("action, error, match", [
    ([100.0, 0.0], ParameterError, "ClipAction"),
    ([0.0, -1e3], ParameterError, "outside the action space"),
    ([np.inf, 0.0], ParameterError, "not finite"),
    ([0.0, 0.0, 0.0], ShapeError, "2 numbers"),
    ("fast", ShapeError, "2 numbers"),
])
def test_an_action_outside_the_space_is_refused_and_changes_nothing(action, error, match):
    env = SlipRobotEnv(PAPER)
    env.reset(seed=9)
    with pytest.raises(error, match=match) as caught:
        env.step(action)
    assert "\n" not in str(caught.value)
    assert env.sample == 0
    observation, *_ = env.step(np.ones(2))
    expected, _, _ = _run(SlipRobotEnv(PAPER), 9, [np.ones(2)])  # as if never refused
    np.testing.assert_array_equal(observation, expected[1])
    clipped = gymnasium.wrappers.ClipAction(SlipRobotEnv(PAPER))
    clipped.reset(seed=9)
    if error is not ShapeError and np.all(np.isfinite(action)):
        _, _, _, _, info = clipped.step(np.array(action))
        w_min, w_max = PAPER.wheel_speed_bounds
        assert np.all((info["wheel_speeds"] >= w_min) & (info["wheel_speeds"] <= w_max))


def test_step_before_reset_and_after_the_episode_ends_is_refused():
    env = SlipRobotEnv(dataclasses.replace(PAPER, steps=3))
    with pytest.raises(ControllerStateError, match="reset"):
        env.step(np.zeros(2))
    env.reset(seed=0)
    for _ in range(3):
        *_, terminated, truncated, _ = env.step(np.zeros(2))
    assert truncated and not terminated
    with pytest.raises(ControllerStateError, match="truncated after the run's 3 steps"):
        env.step(np.zeros(2))
    env = SlipRobotEnv(PAPER)
    env.reset(seed=0)
    terminated, steps = False, 0
    while not terminated:  # full speed on the right wheel: the robot spins out of E
        _, _, terminated, truncated, info = env.step(np.array([0.0, env.action_space.high[1]]))
        steps += 1
    assert np.max(np.abs(info["true_error"]) - PAPER.error_limit) > 0.0 and steps < 160
    with pytest.raises(ControllerStateError, match=f"terminated at sample {steps}"):
        env.step(np.zeros(2))
