"""Command line: ``rlmpc paper --out DIR`` reproduces the paper's experiment;
``rlmpc bench --out DIR`` measures the controller step against the paper, DAQP and peers;
``rlmpc ros``, ``ros-sim``, ``ros-path`` and ``ros-demo`` run rlmpc on ROS 2."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from . import __version__, limits
from ._checks import show as _show
from .cli_arguments import Parser as _Parser
from .cli_arguments import UsageError as _UsageError
from .cli_arguments import file as _file
from .cli_arguments import folder as _folder
from .cli_arguments import integer as _integer
from .cli_arguments import number as _number
from .cli_arguments import one_line as _one_line
from .cli_arguments import output_file as _output_file
from .errors import ParameterError, RlmpcError

if TYPE_CHECKING:
    from .studies.scenario import Scenario

__all__ = ["main"]

ROS_NODES = ("ros", "ros-sim", "ros-path")
# the files of a campaign's folder the command line checks before a campaign starts
CAMPAIGN_FILES = ("campaign.json", "campaign.lock", "runs.parquet", "summary.json",
                  "envelope.png", "final_errors.png")


def _parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="rlmpc",
        description="Robust Laguerre tube MPC for differential-drive robots with wheel slip.",
    )
    parser.add_argument("--version", action="version", version=f"rlmpc {__version__}")
    commands = parser.add_subparsers(dest="command", required=True)
    paper = commands.add_parser(
        "paper", help="run the paper's circle experiment: Table 1 and Figures 2-5",
        description="Run LMPC, robust LMPC, standard MPC and tube MPC on the paper's circle "
                    "with one disturbance sequence; write table1.md/csv, summary.json and "
                    "fig2-fig5 PNGs into --out.")
    paper.add_argument("--out", type=_folder, required=True, help="output folder (created)")
    paper.add_argument("--plant", choices=("linear", "nonlinear"), default="linear",
                       help="linear: Eq. (8) with d in D; nonlinear: slipping robot (default: %(default)s)")
    paper.add_argument("--steps", type=_integer, default=160,
                       help="samples (default: %(default)s, one lap)")
    paper.add_argument("--seed", type=_integer, default=0,
                       help="disturbance/slip seed (default: %(default)s)")
    paper.add_argument("--disturbance", choices=("uniform", "vertex"), default="uniform",
                       help="linear plant: d uniform in D or at its vertices (default: %(default)s)")
    paper.add_argument("--slip-spread", type=_number, default=0.01,
                       help="nonlinear plant: slip drawn in nominal +- this (default: %(default)s)")
    paper.add_argument("--disturbance-set", choices=("box", "slip"), default="box",
                       help="D: the paper's box, or derived from --slip-spread and the wheel "
                            "limits (default: %(default)s)")
    paper.add_argument("--discretisation", choices=("euler", "zoh"), default="euler",
                       help="euler: paper Eq. (6); zoh: exact (default: %(default)s)")
    paper.add_argument("--epsilon", type=_number, default=1e-5,
                       help="minimal-RPI approximation accuracy (default: %(default)s)")
    run = commands.add_parser(
        "run", help="run one scenario file: table, summary and figures like 'paper'",
        description="Run LMPC, robust LMPC, standard MPC and tube MPC on one scenario (TOML or "
                    "YAML; the paper's scenario when none is given) and write table1.md/csv, "
                    "summary.json and fig2-fig5 PNGs into --out.")
    run.add_argument("scenario", type=_file, nargs="?", default=None,
                     help="scenario file (default: the paper's, rlmpc/scenarios/paper.toml)")
    run.add_argument("--out", type=_folder, required=True, help="output folder (created)")
    certify = commands.add_parser(
        "certify", help="certify a scenario on the exact slipping robot: certificate.json")
    certify.add_argument("scenario", type=_file, help="scenario file (TOML or YAML)")
    certify.add_argument("--out", type=_folder, required=True, help="output folder (created)")
    certify.add_argument("--start-box", type=_number, nargs=3, metavar=("EX", "EY", "ETHETA"),
                         help="start box half-widths, m m rad (default: the one start on a "
                              "circle, 0.02 0.02 0.05 along a trajectory)")
    certify.add_argument("--largest", type=_number, help="bisect the slip spread up to this")
    certify.add_argument("--runs", type=_integer, default=0,
                         help="adversarial runs per adversary (default: %(default)s)")
    certify.add_argument("--frontier", action="store_true", help="also the largest certified "
                         "slip for start boxes 0, 0.5, 1, 2 x the start box: frontier.json, .png")
    schema = commands.add_parser(
        "schema", help="write the JSON Schema of scenario files, for editors",
        description="Print the JSON Schema (draft 2020-12) of scenario files, or write it into "
                    "--out. A scenario file that names it gets its keys completed and checked "
                    "by the editor: '#:schema ./scenario.schema.json' as the first line of a "
                    "TOML file, '# yaml-language-server: $schema=./scenario.schema.json' in YAML.")
    schema.add_argument("--out", type=_output_file, default=None,
                        help="output file, replaced atomically (default: standard output)")
    _montecarlo_parser(commands)
    bench = commands.add_parser(
        "bench", help="measure the controller step against the paper, DAQP and peer tools",
        description="Time the controller step of robust LMPC, LMPC, standard MPC and tube MPC, "
                    "the bare DAQP call on the same QPs and the peers (CVXPY, qpsolvers + "
                    "quadprog, do-mpc) on the 'paper', 'stress' and 'figure_eight' scenarios "
                    "(CVXPY alone on the figure-eight's time-varying QPs), interleaved in "
                    "one run; also the offline designs and the closed-loop throughput. Writes "
                    "bench.json, bench.md and three figures (bench_step_times.png, "
                    "bench_ratios.png, bench_design.png) into --out.")
    bench.add_argument("--out", type=_folder, required=True, help="output folder (created)")
    bench.add_argument("--quick", action="store_true",
                       help="a short smoke run: every entry and file, few steps")
    bench.add_argument("--no-peers", action="store_true",
                       help="skip the peers (they need: pip install \"rlmpc[bench]\")")
    bench.add_argument("--steps", type=_integer, default=None,
                       help="timed steps per entry (default: 2000; --quick: 120)")
    bench.add_argument("--seed", type=_integer, default=0,
                       help="disturbance seed (default: %(default)s)")
    bench.add_argument("--campaigns", action="store_true",
                       help="also the campaigns, after the step times (about 2 minutes more): "
                            "the figure-eight's 10,000-run Monte Carlo command timed whole, "
                            "its first 200 runs' figures with the C step against the Python "
                            "step, and the certified campaigns per adversary (circle 1,000 "
                            "runs, eight 1,000 x 200 steps, whole laps); with --quick a few "
                            "runs each")
    bench.add_argument("--lap-runs", type=_integer, default=None,
                       help="with --campaigns: whole-lap runs (9,600 steps) of the certified "
                            "eight per adversary, 0 for none (default: 100, about 35 s for "
                            "the three adversaries; --quick: 1)")
    bench.add_argument("--embedded", action="store_true",
                       help="instead: our exported step against TinyMPC and CVXPYgen (from "
                            "Python, their generated code in C loops, on the emulated "
                            "Cortex-M4F); each peer in its own virtual environment")
    bench.add_argument("--tinympc-venv", default=None, metavar="FOLDER",
                       help="with --embedded: TinyMPC's virtual environment "
                            "(default: build/venv-tinympc)")
    bench.add_argument("--cvxpygen-venv", default=None, metavar="FOLDER",
                       help="with --embedded: CVXPYgen's virtual environment "
                            "(default: build/venv-cvxpygen)")
    bench.add_argument("--no-board", action="store_true",
                       help="with --embedded: skip the emulated Cortex-M4F")
    bench.add_argument("--setup-peers", nargs="?", const="build", default=None,
                       metavar="FOLDER",
                       help="with --embedded: first make the peers' virtual environments "
                            "(tinympc==0.0.8, cvxpygen==1.0.2) in FOLDER/venv-tinympc and "
                            "FOLDER/venv-cvxpygen (default FOLDER: build), or where "
                            "--tinympc-venv / --cvxpygen-venv say; needs the network")
    export = commands.add_parser(
        "export", help="write a scenario's designed controller as self-contained C99",
        description="Design the scenario's controller (--controller, as rlmpc run builds it) "
                    "and write it into --out as C99: the step, its constants, DAQP's "
                    "sources, a Makefile, CMakeLists.txt and a test program with test vectors from rlmpc's Python controller (make check).")
    export.add_argument("scenario", type=_file, nargs="?", default=None,
                        help="scenario file (default: the paper's)")
    export.add_argument("--out", type=_folder, required=True,
                        help="output folder (must not exist: nothing is replaced)")
    export.add_argument("--controller",
                        choices=("robust_lmpc", "lmpc", "mpc", "tube_mpc", "certified"),
                        default="robust_lmpc", help="which controller, as rlmpc run builds it; "
                        "mpc and tube_mpc: standard MPC and tube MPC on the pulse basis (2 Np "
                        "decision variables); certified: the law of a [tube] model = "
                        "\"funnel\" scenario (default: %(default)s)")
    export.add_argument("--precision", choices=("double", "float"), default="double",
                        help="c_float of the generated code and DAQP (default: %(default)s)")
    export.add_argument("--prefix", default="rlmpc_",
                        help="C symbol prefix of the API, lower case (default: %(default)s)")
    export.add_argument("--max-flash", type=_integer, default=limits.DEFAULT_EXPORT_FLASH,
                        metavar="BYTES",
                        help="refuse an export whose estimated flash (constants and code) "
                             "exceeds BYTES (default: %(default)s, the emulated board's)")
    export.add_argument("--streaming", action="store_true",
                        help="a trajectory's controller that stores no reference: the caller "
                             "passes the next Np samples of the reference [v_r, omega_r, "
                             "w_ff_l, w_ff_r] to each step (<prefix>controller_step_preview), "
                             "so a path of any length runs in fixed memory")
    _ros_parsers(commands)
    return parser


def _run_export(args: argparse.Namespace) -> int:
    """The controller ``rlmpc run`` builds for the scenario (:mod:`rlmpc.export.design`),
    written as C99; the arguments are checked before anything is designed."""
    from .export.checks import check_arguments
    from .export.codegen import export_controller
    from .export.design import scenario_controller

    check_arguments(args.out, args.precision, args.prefix, args.max_flash)
    scenario = _scenario(args.scenario)
    if scenario.untimed or scenario.poses is not None:  # [following]: the mode machine too
        from .ros.following_export import run_export
        return run_export(args, scenario)
    controller = scenario_controller(scenario, args.controller, args.precision,
                                     args.max_flash, args.streaming)
    summary = export_controller(
        controller, args.out, precision=args.precision, prefix=args.prefix,
        scenario=str(args.scenario or "paper"), e0=np.array(scenario.initial_error),
        max_flash=args.max_flash, streaming=args.streaming,
        on_warning=lambda text: print(f"rlmpc: warning: {_one_line(text)}", file=sys.stderr))
    print(f"wrote {summary['out']}: {summary['controller']}, {summary['variables']} decision "
          f"variables, {summary['precision']} precision"
          f"{', streaming the reference' if summary['streaming'] else ''}; build and test with: make -C "
          f"{summary['out']} check")
    return 0


def _ros_parsers(commands: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    tail = (" ROS parameters follow --ros-args (e.g. --ros-args -p odom_topic:=/robot/odom); "
            "needs: pip install \"rlmpc[ros]\".")
    node = commands.add_parser(
        "ros", help="the ROS 2 controller node: odom + plan in, cmd_vel + wheel_speeds out",
        description="Track nav_msgs/Path on 'plan' from nav_msgs/Odometry on 'odom'; publish "
                    "geometry_msgs/Twist on 'cmd_vel', the wheel speeds on 'wheel_speeds' "
                    "and a JSON status on 'status', once per sample of the scenario." + tail)
    sim = commands.add_parser(
        "ros-sim", help="a simulated robot node (the scenario's plant) on ROS 2",
        description="Integrate wheel_speeds (or cmd_vel) with the scenario's plant, the "
                    "slipping kinematic robot or the MuJoCo robot, and publish 'odom' and "
                    "'ground_truth' every sample." + tail)
    path = commands.add_parser(
        "ros-path", help="publish the scenario's reference as a nav_msgs/Path on 'plan'",
        description="Wait for the first odometry, then publish the scenario's reference on "
                    "'plan' (transient local), timed from that odometry plus --lead, or "
                    "untimed." + tail)
    for parser in (node, sim, path):
        parser.add_argument("--scenario", type=_file, default=None,
                            help="scenario file (default: the paper's)")
    node.add_argument("--controller", choices=("robust_lmpc", "lmpc", "tube_mpc", "mpc"),
                      default="robust_lmpc", help="(default: %(default)s)")
    for parser in (node, sim):
        parser.add_argument("--record", type=_folder, default=None,
                            help="write what the node did to this JSON file at shutdown "
                                 "(kept in memory until then; without it nothing is kept); "
                                 "its folder must exist and be writable")
    sim.add_argument("--duration", type=_number, default=3600.0,
                     help="seconds of slip drawn for the robot, at least one sample and "
                          "at most rlmpc.limits.MAX_SIM_SAMPLES of them (default: "
                          "%(default)s)")
    path.add_argument("--lead", type=_number, default=2.0,
                      help="s from the first odometry to the path's start, in [0, 3600] "
                           "(default: %(default)s)")
    path.add_argument("--untimed", action="store_true",
                      help="stamp no pose: the controller times the path itself")
    demo = commands.add_parser(
        "ros-demo", help="controller, simulated robot and path publisher on loopback: one lap",
        description="Start 'rlmpc ros', 'rlmpc ros-sim' and 'rlmpc ros-path' as processes on "
                    "loopback (ROS_LOCALHOST_ONLY=1, a domain of their own), run one lap of "
                    "the scenario's path (default: a figure-eight), then the same lap "
                    "without ROS; write summary.json (tracking errors of both, commands, "
                    "dropped samples, latency) and trajectory.png into --out." + tail)
    demo.add_argument("--out", type=_folder, required=True, help="output folder (created)")
    demo.add_argument("--scenario", type=_file, default=None,
                      help="scenario file (default: rlmpc/scenarios/figure_eight.toml)")
    demo.add_argument("--speedup", type=_number, default=1.0,
                      help="simulated seconds per wall second, in [0.01, 100] (default: "
                           "%(default)s); other than 1, the nodes run on the robot's /clock")
    demo.add_argument("--controller", choices=("robust_lmpc", "lmpc", "tube_mpc", "mpc"),
                      default="robust_lmpc", help="(default: %(default)s)")
    demo.add_argument("--untimed", action="store_true",
                      help="publish the path untimed: the controller times it")
    demo.add_argument("--domain-id", type=_integer, default=None,
                      help="ROS_DOMAIN_ID of the demo's nodes (default: a random one in 1-100)")


def _run_ros(args: argparse.Namespace, ros_arguments: list[str]) -> int:
    scenario = _scenario(args.scenario)
    if args.command == "ros":
        from .ros.controller_node import run_controller_node

        return run_controller_node(scenario, ros_arguments, args.record, args.controller)
    if args.command == "ros-sim":
        from .ros.sim_node import run_sim_node

        return run_sim_node(scenario, ros_arguments, args.record, args.duration)
    from .ros.path_node import run_path_node

    return run_path_node(scenario, ros_arguments, args.lead, not args.untimed)


def _run_ros_demo(args: argparse.Namespace) -> int:
    from .ros.demo import run_demo

    summary = run_demo(args.out, args.scenario, args.speedup, args.controller,
                       not args.untimed, args.domain_id)
    ros, direct = summary["ros"], summary["without_ros"]
    latency = summary["latency_odometry_to_command"]
    print(f"one lap of {summary['samples']} samples over ROS 2 in {summary['wall_time_s']:.1f} s"
          f": RMS position error {1e3 * ros['rms_position']:.2f} mm (without ROS "
          f"{1e3 * direct['rms_position']:.2f} mm; largest difference "
          f"{summary['max_error_difference']:.3g}), dropped samples "
          f"{summary['dropped_samples']}, odometry-to-command latency median "
          f"{latency['median_ms']:.3f} ms, p99 {latency['p99_ms']:.3f} ms")
    print(f"wrote:\n  {args.out / 'summary.json'}\n  {args.out / 'trajectory.png'}")
    return 0


def _montecarlo_parser(commands: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    mc = commands.add_parser(
        "montecarlo", help="run a Monte Carlo campaign of one scenario, locally or on Dask",
        description="Run N seeded closed-loop runs of a scenario (the paper's when none is "
                    "given) per grid point, each with its own disturbance or slip realisation; "
                    "write runs.parquet, summary.json, envelope.png and final_errors.png into "
                    "--out. Rerun the same command to resume an interrupted campaign.")
    mc.add_argument("scenario", type=_file, nargs="?", default=None,
                    help="scenario file (default: the paper's, rlmpc/scenarios/paper.toml)")
    mc.add_argument("--runs", type=_integer, required=True, help="runs per grid point")
    mc.add_argument("--out", type=_folder, required=True, help="output folder (created)")
    mc.add_argument("--controllers", default="robust_lmpc,lmpc",
                    help="comma-separated, of lmpc, robust_lmpc, mpc, tube_mpc "
                         "(default: %(default)s)")
    mc.add_argument("--workers", type=_integer, default=None,
                    help="local worker processes (default: the number of CPUs)")
    mc.add_argument("--scheduler", default=None, metavar="ADDRESS",
                    help="submit to this Dask distributed scheduler (e.g. tcp://host:8786) "
                         "instead of local processes; needs the 'dask' extra")
    mc.add_argument("--seed", type=_integer, default=None,
                    help="campaign seed (default: the scenario's campaign.seed, else 0)")
    mc.add_argument("--trace", default="", metavar="RUNS",
                    help="comma-separated run indices whose per-step records are kept")
    mc.add_argument("--chunk-size", type=_integer, default=100,
                    help="runs per task (default: %(default)s)")


def _indices(text: str) -> tuple[int, ...]:
    try:
        return tuple(_integer(part) for part in text.split(",") if part.strip())
    except argparse.ArgumentTypeError:
        raise ParameterError(f"--trace must be comma-separated run indices, got "
                             f"{_show(text)}") from None


def _steps_text(steps: int | list[int]) -> str:
    """Samples per run as printed: one number, or the range over the grid's paths."""
    if isinstance(steps, int):
        return str(steps)
    return f"{min(steps)}-{max(steps)}"


def _check_count(value: int | None, option: str, high: int) -> None:
    """The limit of a count the library takes without one (it refuses counts below 1)."""
    if value is not None and value > high:
        raise ParameterError(f"{option} must be at most {high:,} (rlmpc.limits), got "
                             f"{_show(value)}")


def _run_montecarlo(args: argparse.Namespace) -> int:
    from .files import check_folder
    from .studies.campaign import run_campaign
    from .studies.campaign_spec import CampaignSpec
    from .studies.experiment import LABELS

    _check_count(args.workers, "--workers", limits.MAX_WORKERS)
    scenario, names = _scenario(args.scenario), tuple(
        n.strip() for n in args.controllers.split(",") if n.strip())
    if scenario.untimed or scenario.poses is not None:  # [following]: the path tracker
        from .ros.following_report import run_following
        return run_following(scenario, args.out, (args.runs, names, args.seed))
    check_folder(args.out, CAMPAIGN_FILES, "--out")  # before the campaign, not after it
    spec = CampaignSpec(
        scenario, runs=args.runs, controllers=names,
        seed=args.seed, chunk_size=args.chunk_size, trace=_indices(args.trace))
    result = run_campaign(spec, args.out, workers=args.workers, scheduler=args.scheduler)
    content = json.loads((args.out / "summary.json").read_text())
    campaign = content["campaign"]
    print(f"{campaign['rows']} rows = {spec.runs} runs x {campaign['points']} grid point(s) x "
          f"{len(spec.controllers)} controller(s), {_steps_text(campaign['steps'])} steps; "
          f"{result.chunks_run} of {result.chunks} chunks run now in {result.wall_time_s:.1f} s")
    print(f"{'controller':<12} {'tube exits':>10} {'runs out':>8} {'max gauge':>9} "
          f"{'violations':>10} {'QP failures':>11} {'fallbacks':>9} {'p99 |final e_x| cm':>18}")
    for name, c in content["controllers"].items():
        t = c["totals"]
        print(f"{LABELS[name]:<12} {t['tube_exits']:>10} {t['runs_with_tube_exits']:>8} "
              f"{c['metrics']['max_tube_gauge']['max']:>9.3f} {t['violations']:>10} "
              f"{t['qp_failures']:>11} {t['fallbacks']:>9} "
              f"{100 * c['metrics']['abs_final_ex_m']['p99']:>18.3f}")
    print("wrote:")
    for path in result.written:
        print(f"  {path}")
    return 0


def _run_embedded_bench(args: argparse.Namespace) -> int:
    """``bench --embedded``: every argument, the peers' folders and --out checked first, then
    the peers' environments made (--setup-peers), then the measurement."""
    from dataclasses import replace

    from .bench.embedded.benchmark import QUICK_EMBEDDED, EmbeddedConfig
    from .bench.embedded.environments import check_environment
    from .bench.embedded.peer_setup import plan_setup, setup_peers
    from .bench.report import check_output
    from .bench.runner import run_embedded, write_embedded

    if args.steps is not None or args.no_peers:
        raise ParameterError("--steps and --no-peers do not apply to --embedded (its entries "
                             "replay the paper's 160 steps; a missing peer is reported)")
    if not 0 <= args.seed <= limits.MAX_SEED:
        raise ParameterError(f"--seed must be an integer in [0, 2**64 - 1], got {args.seed}")
    venvs = {name: None if folder is None else check_environment(folder, f"--{name}-venv")
             for name, folder in (("tinympc", args.tinympc_venv),
                                  ("cvxpygen", args.cvxpygen_venv))}
    plans = None if args.setup_peers is None else plan_setup(venvs, Path(args.setup_peers))
    check_output(args.out, embedded=True)
    if plans is not None:
        venvs = dict(setup_peers(plans, echo=lambda line: print(line, file=sys.stderr)))
    config = QUICK_EMBEDDED if args.quick else EmbeddedConfig()
    config = replace(config, seed=args.seed, board=not args.no_board,
                     tinympc_venv=venvs["tinympc"], cvxpygen_venv=venvs["cvxpygen"])
    content = run_embedded(config)
    written = write_embedded(content, args.out)
    for t in content["embedded"]["targets"]:
        verdict = "-" if t["met"] is None else ("met" if t["met"] else "MISSED")
        value = "-" if t["measured"] is None else f"{t['measured']:,.2f}"
        print(f"{t['target']:<62} {value:>10} {t['bound']:>6}  {verdict}")
    for name, entry in content["embedded"]["host"].items():
        if "missing" in entry:
            print(f"missing: {name}: {entry['missing']}")
    print("wrote:")
    for path in written:
        print(f"  {path}")
    return 0


def _run_bench(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from tqdm import tqdm

    from .bench.campaigns import campaigns_config
    from .bench.report import check_output, measured_text
    from .bench.runner import QUICK, BenchConfig, run_benchmark, total_progress, write_benchmark

    _check_count(args.steps, "--steps", limits.MAX_STEPS)
    if args.lap_runs is not None and not args.campaigns:
        raise ParameterError("--lap-runs applies to --campaigns alone: add --campaigns, or "
                             "leave --lap-runs out")
    if args.campaigns and args.embedded:
        raise ParameterError("--campaigns does not apply to --embedded: run them apart")
    if args.embedded:
        return _run_embedded_bench(args)
    alone = [option for option, given in (
        ("--tinympc-venv", args.tinympc_venv is not None),
        ("--cvxpygen-venv", args.cvxpygen_venv is not None), ("--no-board", args.no_board),
        ("--setup-peers", args.setup_peers is not None)) if given]
    if alone:
        raise ParameterError(f"{', '.join(alone)} only appl{'ies' if len(alone) == 1 else 'y'} "
                             "to the embedded benchmark; add --embedded, or leave "
                             f"{'it' if len(alone) == 1 else 'them'} out")
    config = QUICK if args.quick else BenchConfig()
    if args.steps is not None:
        config = replace(config, steps=args.steps, peer_steps=args.steps)
    if not 0 <= args.seed <= limits.MAX_SEED:
        raise ParameterError(f"--seed must be an integer in [0, 2**64 - 1], got {args.seed}")
    config = replace(config, seed=args.seed, peers=not args.no_peers)
    campaigns = campaigns_config(args.quick, args.lap_runs, args.seed) if args.campaigns else None
    check_output(args.out)
    tqdm.monitor_interval = 0  # no monitor thread competing with the timed steps
    with tqdm(total=total_progress(config), unit="step", delay=1.0, file=sys.stderr,
              leave=False) as bar:
        content = run_benchmark(config, progress=bar.update, campaigns=campaigns)
    written = write_benchmark(content, args.out)
    for t in content["targets"]:
        verdict = "-" if t["met"] is None else ("met" if t["met"] else "MISSED")
        print(f"{t['target']:<45} {measured_text(t['measured']):>12} {t['bound']:>10}  "
              f"{verdict}")
    print("wrote:")
    for path in written:
        print(f"  {path}")
    return 0


def _run_paper(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from .studies.scenario import paper_scenario

    scenario = replace(
        paper_scenario(), plant=args.plant, steps=args.steps, seed=args.seed,
        disturbance=args.disturbance, slip_spread=args.slip_spread,
        disturbance_set=args.disturbance_set, epsilon=args.epsilon,
        discretisation=args.discretisation,
    )
    return _run_scenario(scenario, args.out)


def _run_scenario(scenario: Scenario, out: Path) -> int:
    """The four controllers on one scenario: table, summary and figures into ``out``."""
    from tqdm import tqdm

    from .files import check_folder
    from .studies import build
    from .studies.experiment import run_experiment, total_steps
    from .studies.report import REPORT_FILES, summary, terminal_table, tube_lines, write_report

    if scenario.untimed or scenario.poses is not None:  # [following]: the path tracker
        from .ros.following_report import run_following
        return run_following(scenario, out)
    check_folder(out, REPORT_FILES, "--out")  # before the run, not after it
    build.check_sizes(scenario)  # the four controllers' QP windows, before anything is built
    config = build.experiment_config(scenario)  # validates the run settings first
    problem = build.problem(scenario)
    tqdm.monitor_interval = 0  # no monitor thread competing with the timed steps
    # delay: the bar appears only on runs that last more than a second.
    with tqdm(total=total_steps(config), unit="step", delay=1.0, file=sys.stderr,
              leave=False) as bar:
        experiment = run_experiment(config, problem,
                                    progress=lambda done: bar.update(done - bar.n))
    written = write_report(experiment, out)
    content = summary(experiment)
    print(terminal_table(content), end="")
    print("\n" + tube_lines(content["tube"]), end="")
    print("wrote:")
    for path in written:
        print(f"  {path}")
    return 0


def _scenario(path: Path | None) -> Scenario:
    from .studies.scenario import load_scenario, paper_scenario

    return paper_scenario() if path is None else load_scenario(path)


def _run_run(args: argparse.Namespace) -> int:
    return _run_scenario(_scenario(args.scenario), args.out)


def _run_schema(args: argparse.Namespace) -> int:
    """The scenario files' JSON Schema on stdout, or into a file through a temporary one
    (a regular file only: a device node, a FIFO or a link to one is refused, never
    replaced)."""
    from .files import check_target, write_text
    from .studies.schema import scenario_json_schema

    if args.out is not None:
        check_target(args.out, "--out")
        if not args.out.parent.is_dir():
            raise ParameterError(f"--out {_show(str(args.out))}: the folder "
                                 f"{_show(str(args.out.parent))} does not exist; create it "
                                 "first")
    text = json.dumps(scenario_json_schema(), indent=2) + "\n"
    if args.out is None:
        sys.stdout.write(text)
        return 0
    write_text(args.out, text, "--out")
    print(f"wrote {args.out}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``rlmpc`` command; returns the exit code.

    Every refusal (a usage error, a bad value, an unwritable folder) is one line
    ``rlmpc: error: ...`` on stderr and exit code 2; ``--help`` and ``--version`` exit 0.
    """
    words = list(sys.argv[1:] if argv is None else argv)
    ros_arguments: list[str] = []
    if "--ros-args" in words:  # ROS's own arguments, for rclpy
        split = words.index("--ros-args")
        words, ros_arguments = words[:split], words[split:]
    try:
        args = _parser().parse_args(words)
        if ros_arguments and args.command not in ROS_NODES:
            raise _UsageError(f"{args.command}: --ros-args is only for the ROS nodes "
                              f"({', '.join(ROS_NODES)})")
    except _UsageError as e:
        print(f"rlmpc: error: {_one_line(str(e))}", file=sys.stderr)
        return 2
    try:
        if args.command == "paper":
            return _run_paper(args)
        if args.command == "run":
            return _run_run(args)
        if args.command == "schema":
            return _run_schema(args)
        if args.command == "certify":
            from .studies.certify_command import certify_scenario
            print("wrote", certify_scenario(_scenario(args.scenario), args.out, args.start_box,
                                            args.largest, args.runs, args.frontier))
            return 0
        if args.command == "montecarlo":
            return _run_montecarlo(args)
        if args.command == "bench":
            return _run_bench(args)
        if args.command == "export":
            return _run_export(args)
        if args.command in ROS_NODES:
            return _run_ros(args, ros_arguments)
        if args.command == "ros-demo":
            return _run_ros_demo(args)
    except RlmpcError as e:
        print(f"rlmpc: error: {_one_line(str(e))}", file=sys.stderr)
        return 2
    except OSError as e:
        print(f"rlmpc: error: {_one_line(f'cannot write results: {e}')}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        resume = "; rerun the same command to resume" if args.command == "montecarlo" else ""
        print(f"rlmpc: interrupted; no result file was left half-written{resume}",
              file=sys.stderr)
        return 130
    return 2


if __name__ == "__main__":
    sys.exit(main())
