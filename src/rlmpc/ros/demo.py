"""The end-to-end demo, ``rlmpc ros-demo``: controller, simulated robot and path publisher as
three processes on loopback, one lap of a path, and the same lap without ROS.

The three nodes run as ``rlmpc ros``, ``rlmpc ros-sim`` and ``rlmpc ros-path`` in child
processes with ``ROS_LOCALHOST_ONLY=1``, ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` and a
ROS domain of their own; the demo waits until the controller reports ``path_complete``,
stops them with SIGINT and reads their records. It then runs the **same lap without ROS**:
the same controller (built from the scenario on the path the controller received), the same
plant with the slips the simulated robot met, from the same start (the robot at rest at
the initial error): whatever differs comes only from timing (dropped samples, a command
held one sample longer). ``summary.json`` holds both runs' tracking errors, their largest
difference, the commands sent and received, the dropped samples and the latency, in the
controller node from odometry-in to command-out and the round trip seen by the robot.

Everything the nodes would refuse about the scenario (a plant that is not a robot: the
linear error model; measurement noise the simulated robot does not publish), the output
folder and its files are checked before the first node starts and before the folder is
made, so a refused demo leaves nothing behind.
"""

from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

from .._checks import FloatArray
from ..control.qp import QPStatus
from ..errors import ParameterError, RlmpcError
from ..files import check_folder, write_atomically
from ..model.error_model import tracking_error
from ..studies import build
from ..studies.experiment import make_plant
from ..studies.scenario import Scenario, load_scenario
from .messages import ros
from .path_node import scenario_path
from .runtime import write_json
from .sim_node import check_speedup
from .tracker import PathPoses, PathTracker, PreparedPath

__all__ = ["DEFAULT_SCENARIO", "LOOPBACK", "OUTPUT_FILES", "check_demo_scenario", "run_demo"]

DEFAULT_SCENARIO = Path(__file__).resolve().parent.parent / "scenarios" / "figure_eight.toml"
LOOPBACK = {"ROS_LOCALHOST_ONLY": "1", "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
            "RMW_IMPLEMENTATION": "rmw_fastrtps_cpp"}
LEAD = 2.0  # s of wall time between the first odometry and the path's start
STARTUP_TIMEOUT = 120.0  # s of wall time for the nodes to start and find each other
# what the demo writes into its folder: the nodes' logs and records, then its own results
OUTPUT_FILES = ("controller.log", "sim.log", "path.log", "controller.json", "sim.json",
                "summary.json", "trajectory.png")


def check_demo_scenario(scenario: Scenario, path: Path) -> None:
    """Refuse a scenario the simulated robot node refuses (:func:`~.sim_node.sim_plant`),
    before any node starts.

    Raises:
        ParameterError: its plant is the linear error model, or it adds measurement noise.
    """
    if scenario.plant == "linear":
        raise ParameterError(
            f"the demo's simulated robot needs a robot plant, but {str(path)!r} has [run] "
            "plant = \"linear\" (the error model, no robot to drive); set plant = "
            "\"nonlinear\" or \"mujoco\", or leave --scenario out for the figure-eight")
    if scenario.measurement_noise is not None:
        raise ParameterError(f"the demo's simulated robot publishes exact odometry, but "
                             f"{str(path)!r} sets [plant] measurement_noise; remove it")


def _figures(errors: FloatArray) -> dict[str, float]:
    distance = np.hypot(errors[:, 0], errors[:, 1])
    return {"rms_position": float(np.sqrt(np.mean(distance ** 2))),
            "max_position": float(np.max(distance)),
            "final_position": float(distance[-1]),
            "rms_heading": float(np.sqrt(np.mean(errors[:, 2] ** 2)))}


def _percentiles(values: list[float]) -> dict[str, float | None]:
    if not values:
        return {"median_ms": None, "p99_ms": None, "max_ms": None}
    array = 1e3 * np.asarray(values)
    return {"median_ms": float(np.median(array)), "p99_ms": float(np.percentile(array, 99)),
            "max_ms": float(np.max(array))}


@contextmanager
def _environment(values: dict[str, str]) -> Iterator[None]:
    saved = {name: os.environ.get(name) for name in values}
    os.environ.update(values)
    try:
        yield
    finally:
        for name, value in saved.items():
            if value is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = value


def _stop(processes: list[subprocess.Popen[bytes]]) -> None:
    for process in processes:
        if process.poll() is None:
            process.send_signal(signal.SIGINT)
    deadline = time.monotonic() + 20.0
    for process in processes:
        try:
            process.wait(max(0.1, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()


def run_demo(out: Path, scenario_file: Path | None = None, speedup: float = 1.0,
             controller: str = "robust_lmpc", timed: bool = True,
             domain_id: int | None = None) -> dict[str, Any]:
    """Run the demo (module docstring) into ``out``; returns the summary it writes.

    Raises:
        ParameterError: a speedup outside [MIN_SPEEDUP, MAX_SPEEDUP], a bad domain id, a
            scenario the simulated robot refuses (:func:`check_demo_scenario`) or an
            ``out`` that cannot be written (an OutputPathError), before anything starts.
        RlmpcError: a node that fails to start or a lap that does not complete.
    """
    speedup = check_speedup(speedup, "speedup (--speedup)")
    if domain_id is not None and (isinstance(domain_id, bool)
                                  or not isinstance(domain_id, (int, np.integer))):
        raise ParameterError(f"domain_id must be an integer in [0, 101], got {domain_id!r}")
    domain = random.randint(1, 100) if domain_id is None else int(domain_id)
    if not 0 <= domain <= 101:
        raise ParameterError(f"domain_id must lie in [0, 101], got {domain_id!r}")
    path = DEFAULT_SCENARIO if scenario_file is None else Path(scenario_file)
    scenario = load_scenario(path)
    check_demo_scenario(scenario, path)
    lap = scenario_path(scenario)
    out = check_folder(Path(out), OUTPUT_FILES, "--out")
    out.mkdir(parents=True, exist_ok=True)
    environment = {**LOOPBACK, "ROS_DOMAIN_ID": str(domain)}
    clock = [] if speedup == 1.0 else ["-p", "use_sim_time:=true"]
    command = [sys.executable, "-m", "rlmpc"]
    logs = {name: open(out / f"{name}.log", "wb")  # noqa: SIM115 - closed in the finally
            for name in ("controller", "sim", "path")}
    processes: list[subprocess.Popen[bytes]] = []
    child_environment = {**os.environ, **environment}

    def start(name: str, arguments: list[str]) -> None:
        processes.append(subprocess.Popen([*command, *arguments], env=child_environment,
                                          stdout=logs[name], stderr=subprocess.STDOUT))

    started = time.monotonic()
    try:
        with _environment(environment):
            r = ros()
            context = r.rclpy.context.Context()
            r.rclpy.init(context=context, domain_id=domain)
            try:
                node = r.rclpy.node.Node("rlmpc_demo", context=context)
                executor = r.rclpy.executors.SingleThreadedExecutor(context=context)
                executor.add_node(node)
                done: list[str] = []

                def on_status(message: Any) -> None:
                    if json.loads(message.data).get("state") == "path_complete":
                        done.append(message.data)

                node.create_subscription(r.std.String, "status", on_status, 10)
                start("controller", ["ros", "--scenario", str(path), "--controller",
                                     controller, "--record", str(out / "controller.json"),
                                     "--ros-args", *clock])
                path_arguments = ["ros-path", "--scenario", str(path), "--lead",
                                  str(LEAD * speedup)]
                start("path", [*path_arguments, *([] if timed else ["--untimed"])])
                _wait(executor, node, processes, lambda: (
                    node.count_subscribers("odom") >= 2 and node.count_subscribers("plan") >= 1
                    and node.count_publishers("status") >= 1), "the controller and path nodes")
                start("sim", ["ros-sim", "--scenario", str(path), "--record",
                              str(out / "sim.json"), "--ros-args", "-p",
                              f"speedup:={float(speedup)}"])
                lap_time = LEAD + lap.duration / speedup
                _wait(executor, node, processes, lambda: bool(done), "the lap",
                      STARTUP_TIMEOUT + 3.0 * lap_time)
            finally:
                r.rclpy.try_shutdown(context=context)
    finally:
        _stop(processes)
        for log in logs.values():
            log.close()
    wall = time.monotonic() - started
    summary, runs = _summarise(scenario, controller, out, speedup, wall)
    write_json(out / "summary.json", summary)
    _figure(out / "trajectory.png", runs)
    return summary


def _wait(executor: Any, node: Any, processes: list[subprocess.Popen[bytes]],
          ready: Any, what: str, timeout: float = STARTUP_TIMEOUT) -> None:
    deadline = time.monotonic() + timeout
    while not ready():
        failed = [p for p in processes if p.poll() is not None]
        if failed:
            raise RlmpcError(f"a node exited (code {failed[0].returncode}) while waiting for "
                             f"{what}; see its log in the output folder")
        if time.monotonic() > deadline:
            raise RlmpcError(f"{what} did not get ready within {timeout:.0f} s; see the logs "
                             "in the output folder")
        executor.spin_once(timeout_sec=0.05)


def _summarise(scenario: Scenario, controller: str, out: Path, speedup: float,
               wall: float) -> tuple[dict[str, Any], dict[str, FloatArray]]:
    """Both runs' figures from the nodes' records, and the run without ROS; and the poses
    of the reference and both runs, for the figure."""
    # the path as the node received and prepared it (an untimed one timed from rest)
    node_record = json.loads((out / "controller.json").read_text())
    if not node_record["paths"]:
        raise RlmpcError("the controller received no path; see controller.log and path.log")
    received = node_record["paths"][-1]
    tracker = PathTracker(scenario, controller)
    prepared = tracker.prepare(PathPoses(np.array(received["poses"]), None if
                                         received["times"] is None
                                         else np.array(received["times"])))
    lap = prepared.trajectory
    sim = json.loads((out / "sim.json").read_text())
    ts = float(sim["ts"])
    steps = [row for row in node_record["steps"] if not row.get("event")]
    tracked = [row for row in steps if row["state"] == "tracking"]
    if not tracked:
        raise RlmpcError("the controller never tracked the path; see controller.log")
    joined = int(tracked[0]["sample"])  # an untimed path is joined at its nearest sample
    samples = lap.steps - joined
    # the odometry index of the path's sample 0 (both clocks count whole samples)
    first = round((node_record["origin"] - sim["origin"]) / ts)
    poses = np.array(sim["poses"])
    if first < 0 or first + lap.steps >= poses.shape[0]:
        raise RlmpcError(f"the simulated robot's record ({poses.shape[0]} poses) does not "
                         "cover the lap; see sim.log")
    window = slice(first + joined, first + lap.steps + 1)
    ros_errors = np.array([tracking_error(q, lap.poses[joined + j])
                           for j, q in enumerate(poses[window])])
    slips = np.array(sim["slip"]).reshape(-1, 2)[first:first + lap.steps]
    direct_errors, direct_poses, direct_failures = _without_ros(scenario, tracker, prepared, joined,
                                               poses[window.start], slips)
    dropped = int(np.sum(np.array(sim["dropped"][window.start:window.stop - 1], dtype=bool)))
    latency = [row["latency"] for row in tracked if row.get("latency") is not None]
    return {
        "controller": controller,
        "speedup": speedup,
        "wall_time_s": wall,
        "samples": samples,
        "ts": ts,
        "ros": _figures(ros_errors),
        "without_ros": _figures(direct_errors),
        "max_error_difference": float(np.max(np.abs(ros_errors - direct_errors))),
        "commands_sent": len(steps),
        "commands_tracking": len(tracked),
        "commands_received": int(sim["commands_received"]),
        "dropped_samples": dropped,
        "skipped_by_controller": int(sum(row.get("dropped", 0) for row in tracked)),
        "latency_odometry_to_command": _percentiles(latency),
        "latency_round_trip": _percentiles(sim["round_trips"]),
        "qp_failures": sum(row["qp_status"] != "optimal" for row in tracked),
        "qp_failures_without_ros": direct_failures,
        "fallbacks": sum(row["plan_source"] != "optimal" for row in tracked),
        "saturated": sum(bool(row["saturated"]) for row in tracked),
        "recoveries": sum(bool(row["recovered"]) for row in tracked),
        "max_tube_gauge": max((row["tube_gauge"] for row in tracked
                               if row["tube_gauge"] is not None), default=None),
        "events": [row["message"] for row in node_record["steps"] if row.get("event")],
    }, {"reference": lap.poses, "ros": poses[window], "without_ros": direct_poses}


def _without_ros(scenario: Scenario, tracker: PathTracker, prepared: PreparedPath,
                 joined: int, pose: FloatArray, slips: FloatArray
                 ) -> tuple[FloatArray, FloatArray, int]:
    """The lap without ROS from sample ``joined`` on: the controller of the path the node
    received, on the robot with the slips the simulated robot met (``slips[k]`` at sample
    k), from rest at ``pose`` (module docstring); its errors, poses and QP failures."""
    trajectory, follower = prepared.trajectory, prepared.controller
    problem = build.problem_on(scenario, trajectory, tracker.envelope)
    e0 = tracking_error(pose, trajectory.poses[joined])
    if scenario.plant == "mujoco" and joined:
        raise RlmpcError(f"the MuJoCo robot joined the path at sample {joined}; the run "
                         "without ROS starts at sample 0: publish the path timed")
    plant = make_plant(tracker.config, problem, slips, tracker.config.seed)
    plant.reset(e0, rolling=False)  # type: ignore[call-arg]
    if joined:  # the kinematic robot, placed at sample `joined`
        plant.pose, plant.time, plant.error = pose.copy(), joined * trajectory.ts, e0
    e = plant.error
    follower.reset(e, np.zeros(2), start=joined)
    errors, poses, failures = [plant.error], [plant.pose.copy()], 0
    for k in range(joined, trajectory.steps):
        step = follower.step(e)
        failures += step.status != QPStatus.OPTIMAL
        e = plant.step(k, step.wheel_speeds)
        errors.append(plant.error)
        poses.append(plant.pose.copy())
    return np.array(errors), np.array(poses), failures


def _figure(path: Path, runs: dict[str, FloatArray]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, axes = plt.subplots(figsize=(6.0, 4.5))
    axes.plot(*runs["reference"][:, :2].T, "k--", lw=1.0, label="reference (path)")
    axes.plot(*runs["without_ros"][:, :2].T, color="tab:blue", lw=2.5, alpha=0.5,
              label="without ROS")
    axes.plot(*runs["ros"][:, :2].T, color="tab:red", lw=1.0, label="over ROS 2")
    axes.set_aspect("equal")
    axes.set_xlabel("x (m)")
    axes.set_ylabel("y (m)")
    axes.legend(loc="best", fontsize=8)
    figure.tight_layout()
    try:
        write_atomically(path, lambda temporary: figure.savefig(temporary, dpi=120,
                                                                format="png"))
    finally:
        plt.close(figure)

