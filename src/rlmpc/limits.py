"""Resource limits: the largest problem rlmpc agrees to build, checked before anything is built.

Every limit is generous for real use (the paper's values are in brackets) and small enough
that a run which passes the checks fits in memory and starts within seconds. The scenario
schema (:mod:`rlmpc.studies.scenario`), the command line and the constructors of
:class:`~rlmpc.control.laguerre.LaguerreBasis`,
:class:`~rlmpc.studies.experiment.ExperimentConfig` and
:class:`~rlmpc.studies.campaign_spec.CampaignSpec` refuse a value past its limit with a one-line
:class:`~rlmpc.errors.ParameterError` (a :class:`~rlmpc.errors.ScenarioError` for files) that
names the value, the limit and, when memory is the reason, the memory it would take.

========================== ================ =============================================
limit                      value            what it bounds
========================== ================ =============================================
MAX_HORIZON                5,000 [15]       the horizon Np of a Laguerre basis
MAX_LAGUERRE_ORDER         500 [2]          the order N_j of one input (Np if pulse)
MAX_INPUTS                 16 [2]           inputs m of a Laguerre basis
MAX_DECISION_VARIABLES     1,000 [4; 30]    sum_j N_j; MPC's pulse basis has m Np, so a
                                            scenario's Np is at most 500
MAX_MATRIX_BYTES           1e9              float64 matrices of one controller (estimated;
                                            along a trajectory, its QP windows); also the
                                            facet form of a zonotope (facet_bytes)
MAX_ZONOTOPE_GENERATORS    400 [90; 120]    generators of the tube set Z (s terms of
                                            A_K^i D' times the generators of D')
MAX_STEPS                  2,000,000 [160]  samples of one closed-loop run
MAX_RUNS                   1,000,000        Monte Carlo runs per grid point
MAX_CAMPAIGN_ROWS          10,000,000       runs x grid points x controllers
MAX_CHUNKS                 100,000          tasks of a campaign (grid points x runs/chunk)
MAX_WORKERS                256              local worker processes
MAX_GRID_POINTS            1,000            product of the campaign.grid list lengths
MIN_EPSILON                1e-12 [1e-5]     accuracy of the minimal-RPI approximation
MAX_SEED                   2**64 - 1        every seed (a uint64, as run seeds are)
MAX_LENGTH                 1e4 [3]          |lengths| in m and |angles| in rad
MAX_WHEEL_SPEED            1e5 [20]         |wheel speeds| and angular rates, rad/s
MAX_TIME                   1e4 [0.2]        the sampling time, s
MAX_WEIGHT                 1e9 [3000]       |entries| of the weights Q and R (files)
MAX_FILE_BYTES             100,000 [1.5 kB] bytes of a scenario file
MAX_NESTING                32 [3]           nesting of lists and tables in a file
MAX_PATH_FILE_BYTES        10,000,000       bytes of a path (CSV) file
MAX_PATH_FILE_ROWS         10,000 [11]      lines of a path file (rows, header, comments,
                                            blank lines), counted before parsing
MAX_PATH_LINE_CHARACTERS   1,000 [12]       characters of one line of a path file
MAX_PATH_POINTS            100,000          waypoints or rows of one reference path
MAX_YAML_MERGED            10,000           entries copied by YAML merge keys (<<)
MAX_WHEEL_ACCELERATION     1e6 [none]       wheel acceleration limit, rad/s^2
MAX_FRICTION               100 [1]          floor friction coefficient of the MuJoCo robot
MAX_PHYSICAL               1e6              masses (kg), drag (N s/m), torque (N m), servo
                                            gain of the MuJoCo robot; slip event times (s)
SHOWN_CHARACTERS           80               characters of a value echoed in a message
MAX_PEER_RESULT_BYTES      16,000,000 [50k] bytes of an embedded peer job's JSON result
MAX_QUOTED_PEER_CHARACTERS 2,000            characters quoted from a peer's output in a
                                            reason (its first and last 1,000)
EXPORT_MAX_VARIABLES       64 [4]           decision variables of one QP of an exported
                                            controller (the C step's RLMPC_MAX_SIZE)
MAX_EXPORT_CONDITION       1e4 [445]        condition number of an exported QP's Hessian
                                            (where the C and Python steps agree to 1e-12)
DEFAULT_EXPORT_FLASH       4 MiB            rlmpc export --max-flash (the board's flash)
MAX_EXPORT_FLASH           64 MB            the largest --max-flash (bounds the .c written)
MIN_TUBE_REGION            1e-6 [5e-4]      half-widths of a nonlinear tube's region R (m, rad,
                                            rad/s)
MIN_REDESIGN_STEP          1e-4 [0.01]      slip resolution of the slip-estimating re-designs
MAX_RUN_STEPS              250,000 [160]    samples of one scenario run (its traces within
                                            MAX_RUN_BYTES at RUN_BYTES_PER_STEP)
MAX_RUN_BYTES              1e9              traces of one run: every controller x steps
                                            (run_bytes), the reference's samples
EXPORT_MAX_VARIABLES       64 [4]           decision variables of one QP of an exported
                                            controller (the C step's RLMPC_MAX_SIZE)
MAX_EXPORT_CONDITION       1e4 [445]        condition number of an exported QP's Hessian
                                            (where the C and Python steps agree to 1e-12)
DEFAULT_EXPORT_FLASH       4 MiB            rlmpc export --max-flash (the board's flash)
MAX_EXPORT_FLASH           64 MB            the largest --max-flash (bounds the .c written)
MAX_REMAINDER_BOXES        100,000 [1,728]  sub-boxes of one remainder bound (its pieces'
                                            product, times the envelope's cells)
MAX_ENVELOPE_CELLS         256 [32]         cells of a speed envelope's remainder bound
MAX_SET_ITERATIONS         10,000 [60]      iterations of a set computation's loop (fixed
                                            points, pre-sets, terminal-set steps)
MAX_FEASIBLE_SET_ENTRIES   25,000 [1,204]   entries of each LP of an invariant feasible set
                                            (feasible_set_entries; MPC's pulse basis 5,676)
MAX_FEASIBLE_SET_LPS       2,000 [593]      LPs of one invariant feasible set
MAX_ENCLOSURE_GRID         10,000 [513]     turn rates of an envelope's ZOH enclosure
========================== ================ =============================================
"""

from __future__ import annotations

import math

__all__ = [
    "BYTES_PER_STEP", "MAX_CAMPAIGN_ROWS", "MAX_CHUNKS", "MAX_DECISION_VARIABLES",
    "MAX_FILE_BYTES", "MAX_FRICTION", "MAX_GRID_POINTS", "MAX_PHYSICAL",
    "MAX_WHEEL_ACCELERATION", "MAX_HORIZON", "MAX_INPUTS", "MAX_LAGUERRE_ORDER",
    "MAX_LENGTH", "MAX_MATRIX_BYTES", "MAX_NESTING", "MAX_PATH_FILE_BYTES",
    "MAX_PATH_FILE_ROWS", "MAX_PATH_LINE_CHARACTERS", "MAX_PATH_POINTS",
    "MAX_RUNS", "MAX_SEED", "MAX_STEPS",
    "MAX_TIME", "MAX_WEIGHT", "MAX_WHEEL_SPEED", "MAX_WORKERS", "MAX_YAML_MERGED",
    "MAX_ZONOTOPE_GENERATORS", "MIN_EPSILON", "SHOWN_CHARACTERS", "basis_bytes",
    "experiment_bytes", "facet_bytes", "format_bytes", "trajectory_bytes",
]

MAX_HORIZON = 5_000
MAX_LAGUERRE_ORDER = 500
MAX_INPUTS = 16
MAX_DECISION_VARIABLES = 1_000
MAX_MATRIX_BYTES = 1_000_000_000
# The tube set Z in R^3 has up to p (p - 1) facets: 400 generators keep its facet form and one
# support evaluation over it within 0.52 GB (facet_bytes); the paper's Z has 90, the
# figure-eight's 120, and 201 and 320 at the finest epsilon (MIN_EPSILON). A degenerate scenario (a 1e-9 m circle: A_K's spectral radius near 1)
# asked for 2,817 and 2.33 GiB.
MAX_ZONOTOPE_GENERATORS = 400
MAX_STEPS = 2_000_000
MAX_RUNS = 1_000_000
MAX_CAMPAIGN_ROWS = 10_000_000
MAX_CHUNKS = 100_000
MAX_WORKERS = 256
MAX_GRID_POINTS = 1_000
MIN_EPSILON = 1e-12
MAX_SEED = 2**64 - 1
MAX_LENGTH = 1e4
MAX_WHEEL_SPEED = 1e5
MAX_TIME = 1e4
MAX_WEIGHT = 1e9
MAX_FILE_BYTES = 100_000
MAX_YAML_MERGED = 10_000
MAX_WHEEL_ACCELERATION = 1e6
MAX_FRICTION = 100.0
MAX_PHYSICAL = 1e6
MAX_NESTING = 32
MAX_PATH_FILE_BYTES = 10_000_000
MAX_PATH_POINTS = 100_000
# An untimed path of n rows is resampled on 8 n points and profiled point by point: 10,000
# rows take 0.4 s and 60 MB (measured); 99,999 took 4 s and 570 MB. A timed log at
# 50 Hz fills 10,000 rows in 200 s.
MAX_PATH_FILE_ROWS = 10_000
# A row of four float64 numbers at full precision has about 100 characters; csv's own field
# limit (131,072) would otherwise be the first to refuse, with a traceback.
MAX_PATH_LINE_CHARACTERS = 1_000
SHOWN_CHARACTERS = 80

# Measured: run_experiment keeps about 2.4 kB per step at its peak (four controllers, two
# disturbance-free runs, per-step records of each); rounded up.
BYTES_PER_STEP = 2_500
_STATES = 3  # e = [e_x, e_y, e_theta]


def basis_bytes(orders: tuple[int, ...] | list[int], horizon: int) -> int:
    """Estimated memory (bytes) of the matrices one controller builds for this basis.

    The Laguerre networks (N_j x N_j each), the input map (Np m x sum N_j) and the condensed
    prediction and constraint matrices (about 2 (n + m) Np rows of sum N_j), in float64.
    Only an estimate: it is what the refusal message reports, the limits are what is checked.
    """
    inputs, size = len(orders), sum(orders)
    networks = sum(n * n for n in orders)
    rows = horizon * (inputs + 2 * (_STATES + inputs) + _STATES)
    return 8 * (networks + rows * size)


def trajectory_bytes(samples: int, horizon: int, variables: int, inputs: int = 2,
                     qps: int = 4) -> int:
    """Estimated memory (bytes) a controller holds along a trajectory of ``samples`` samples.

    Per sample: the model along it (A(k), B(k), w_ff(k)), held twice (the Python step's arrays
    and the native step's copy), each of the ``qps`` QPs' input box (robust LMPC holds four
    QPs) and the feedforward's steps. Per QP, one window (its rows times the few maps that
    hold them, its DAQP model and its condensation), condensed when its sample is planned
    for, so that part does not grow with the path. About 0.4 kB per sample for the paper's
    network; checked against MAX_MATRIX_BYTES before anything is built."""
    per_sample = 2 * (_STATES * _STATES + _STATES * inputs + inputs) + qps * 2 * inputs + inputs
    rows = horizon * (2 * inputs + _STATES)
    window = (rows * (5 * variables + 4 * (_STATES + inputs) + 6)
              + horizon * _STATES * (_STATES + variables))
    return 8 * (samples * per_sample + qps * window)


def facet_bytes(dimension: int, generators: int) -> int:
    """Estimated memory (bytes) of the facet form of a zonotope of p = ``generators``
    generators in R^n, n = ``dimension``: its up to ``2 C(p, n - 1)`` facet normals (n
    floats each) and one support evaluation over them (``|F G|``, p floats each), float64.
    An upper bound (parallel generators share facets); checked before any facet is built."""
    candidates = 2 * math.comb(max(generators, 0), max(dimension - 1, 0))
    return 8 * candidates * (dimension + generators)


def experiment_bytes(steps: int) -> int:
    """Estimated peak memory (bytes) of the four-controller experiment of ``steps`` samples."""
    return BYTES_PER_STEP * steps


def format_bytes(count: int | float) -> str:
    """``count`` bytes as a short text in powers of 1000, e.g. ``2.5 TB``."""
    try:
        value = float(count)
    except OverflowError:  # an int past 1e308: no float, and no need for precision
        return "more than 1e+300 B"
    for unit in ("B", "kB", "MB", "GB", "TB", "PB"):
        if value < 1000.0:
            return f"{value:.3g} {unit}"
        value /= 1000.0
    return f"{value:.3g} EB"


# --- The MuJoCo robot (rlmpc.robots.mujoco_robot) --------------------------------------
# Physical ranges, checked by MujocoRobot before any model is built. Outside them MuJoCo
# either refuses the model (a body lighter than its mjMINVAL) or integrates it unstably; the
# stability bounds were measured on the paper's robot (r = 0.05 m) in closed loop, and the
# run-time divergence check of MujocoPlant stays as the last line.
MIN_MASS = 1e-3  # kg [1; 0.1]: chassis and wheel masses (a wheel of 1 g)
MAX_MASS = 1e4  # kg: a 10 t vehicle
MIN_PHYSICS_TIMESTEP = 1e-5  # s [0.002]: below, a sample costs thousands of physics steps
# s: the floor's contact time constant is 2 timesteps; past 0.01 s it is softer than
# MuJoCo's default (0.02 s) and the robot sinks into the floor (0.1 s diverges).
MAX_PHYSICS_TIMESTEP = 0.01
# Physics steps per sample Ts / timestep [100]: about 6-10 us each on one core, so a sample
# costs at most about 0.1 s (the paper's four controllers x 160 samples: about a minute).
MAX_PHYSICS_SUBSTEPS = 10_000
MAX_TORQUE = 1e4  # N m [0.3]: the wheel servos' torque limit
MAX_SERVO_GAIN = 1e6  # N m s/rad [0.5]: the wheel servos' velocity gain
MAX_GROUND_DRAG = 1e5  # N s/m [0.5]
# ground_drag x timestep / total mass: the share of the chassis velocity the drag removes
# in one physics step (implicitly integrated). Measured: 20 runs at timesteps 0.002 and
# 0.01 s; 50 diverges at 0.01 s, 167 at 0.002 s.
MAX_DRAG_RATE = 20.0
# torque_limit x timestep^2 / wheel inertia (rad): how far the torque limit turns a free
# wheel in one physics step. Measured: 0.4 and 0.75 run, 1.0 and 1.2 diverge on the paper's
# masses; a chassis much lighter than the torque can carry (1 g) diverges well below.
MAX_WHEEL_KICK = 0.5

__all__ += [
    "MAX_DRAG_RATE", "MAX_GROUND_DRAG", "MAX_MASS", "MAX_PHYSICS_SUBSTEPS",
    "MAX_PHYSICS_TIMESTEP", "MAX_SERVO_GAIN", "MAX_TORQUE", "MAX_WHEEL_KICK", "MIN_MASS",
    "MIN_PHYSICS_TIMESTEP",
]

# --- the ROS 2 nodes (rlmpc.ros) ---------------------------------------------------------
# ROS 2 time is int64 nanoseconds, at most 9.2e9 s: a stamp or a path's time past MAX_STAMP
# (in s, either sign) is no ROS time, and (t - t_0) / Ts stays an exact sample count below it.
MAX_STAMP = 1e10
# The controller node's max_future_stamp (s): how far an odometry stamp may lead the node's
# clock. A stamp that far ahead is believed, so the command it answers may be held (no
# watchdog) that long: an hour is the most that can make sense, the default is 1 s.
MAX_FUTURE_STAMP = 3600.0
# ros-sim: per sample of --duration the node draws 16 B of slip at start and, while it runs,
# keeps about 560 B (pose, command, slip and dropped flag); writing its record takes about
# 660 B more (lists and JSON; measured with tracemalloc over 20,000 samples of the
# figure-eight). Rounded up: 1.5 kB a sample, so MAX_SIM_SAMPLES (27.8 h at Ts = 0.2 s)
# stays under 0.75 GB.
SIM_BYTES_PER_SAMPLE = 1_500
MAX_SIM_SAMPLES = 500_000
# Simulated seconds per wall second of ros-sim and ros-demo: below MIN_SPEEDUP a sample of
# 0.2 s takes more than 20 s of wall time; above MAX_SPEEDUP the nodes no longer keep up.
MIN_SPEEDUP = 0.01
MAX_SPEEDUP = 100.0
# ros-path --lead (s): the path starts this long after the first odometry.
MAX_LEAD = 3600.0

__all__ += ["MAX_FUTURE_STAMP", "MAX_LEAD", "MAX_SIM_SAMPLES", "MAX_SPEEDUP", "MAX_STAMP",
            "MIN_SPEEDUP", "SIM_BYTES_PER_SAMPLE"]

# --- rlmpc export (rlmpc.export.checks) ------------------------------------------------------
# The C step's fixed buffers (rlmpc.h: RLMPC_MAX_SIZE, RLMPC_MAX_OUTPUTS); a test reads them
# from the header, so the two cannot drift.
EXPORT_MAX_VARIABLES = 64
EXPORT_MAX_OUTPUTS = 16
# Measured (robust LMPC and LMPC, native C step against the Python step on closed loops
# off the model, 120 steps): every basis whose Hessian had condition number <= 5e4 agreed
# to 6.6e-13 rad/s or better, 2.85e5 differed by 2.3e-12, 7.5e10 by 0.34 and 7e22 (64
# variables) by 8e-6 rad/s. The shipped examples have 41 to 629; 1e4 keeps a margin.
MAX_EXPORT_CONDITION = 1e4
# Flash of an export: the constants at 8 (4 in float) bytes each plus the step's and DAQP's
# code, 114 kB in double and 88 kB in float (arm-none-eabi-gcc -O3, Cortex-M4F), rounded up.
EXPORT_CODE_BYTES = 128_000
DEFAULT_EXPORT_FLASH = 4 * 1024 * 1024  # the emulated board's flash (rlmpc/export/board/board.ld)
# The generated .c takes about 26 characters a constant, so 64 MB of float constants is a
# 420 MB file: the largest budget that still writes in bounded time.
MAX_EXPORT_FLASH = 64_000_000
# Constant tables past this size are reported (a warning with the size) before they are written.
LARGE_EXPORT_BYTES = 256_000

__all__ += ["DEFAULT_EXPORT_FLASH", "EXPORT_CODE_BYTES", "EXPORT_MAX_OUTPUTS",
            "EXPORT_MAX_VARIABLES", "LARGE_EXPORT_BYTES", "MAX_EXPORT_CONDITION",
            "MAX_EXPORT_FLASH"]

# --- The embedded benchmark's peers (rlmpc.bench.embedded.environments) ---------------
# A peer job's result holds 160 steps of timings, inputs and errors: about 50 kB. Anything
# past this limit is not read (a peer's output is never trusted to be small).
MAX_PEER_RESULT_BYTES = 16_000_000
# What is quoted from a peer's output (a status, the tail of its stderr) into bench.json,
# bench.md and the terminal: its first and last half of this many characters, and its size.
MAX_QUOTED_PEER_CHARACTERS = 2_000

__all__ += ["MAX_PEER_RESULT_BYTES", "MAX_QUOTED_PEER_CHARACTERS"]

# --- One run of a scenario (rlmpc.studies.experiment, rlmpc.studies.build) ---------------
# A nonlinear tube's region R below a micrometre (a microradian, a microradian per second)
# is finer than any wheel encoder or odometry resolves, and its remainder bound degenerates
# in float64: 1e-300 m failed inside Qhull; the shipped certified eight uses 5e-4 m.
MIN_TUBE_REGION = 1e-6
# The slip estimator's re-design resolution: 1e-4 (0.01 % slip) is far below what it
# estimates from odometry; below, every sample re-designs and round(slip / step) overflows
# (5e-324 did).
MIN_REDESIGN_STEP = 1e-4
# A run keeps, per step and for each of the four controllers, its record (errors, nominal,
# poses, reference, inputs, status, times, gauges) and the Python loop's step records.
# Measured (peak RSS, 2,000 and 32,000 steps): 2.3 kB per step on the linear plant, 2.7 kB
# on the slipping robot, 3.0 kB with slip estimation; rounded up. 2,000,000 steps (the
# former file maximum) ended in a MemoryError after 84 s at 3.7 GB.
RUN_BYTES_PER_STEP = 3_500
MAX_RUN_BYTES = 1_000_000_000
# 250,000 x 3.5 kB = 0.88 GB: the most a scenario's [run] steps may ask for. Measured: the
# linear plant runs 32,000 steps in 4 s, the slipping robot in 21 s (with estimation 32 s).
MAX_RUN_STEPS = 250_000


def run_bytes(steps: int, samples: int = 0) -> int:
    """Estimated peak memory (bytes) of one four-controller run of ``steps`` samples on a
    reference of ``samples`` samples (0: the circle): RUN_BYTES_PER_STEP per step, and the
    reference's poses, velocities and model along it (A(k), B(k), w_ff(k): 8 (3 + 2 + 9 + 6
    + 2) bytes a sample, held by each of the four controllers)."""
    return RUN_BYTES_PER_STEP * steps + 4 * 8 * 22 * samples


__all__ += ["MAX_RUN_BYTES", "MAX_RUN_STEPS", "MIN_REDESIGN_STEP", "MIN_TUBE_REGION",
            "RUN_BYTES_PER_STEP", "run_bytes"]

# --- Set computations (rlmpc.sets; the certified tubes of rlmpc.control.nonlinear_tube) ----
# A remainder bound (rlmpc.sets.remainder) evaluates the mean-value form on every sub-box at
# once. Measured on this machine: about 37 us and 0.93 kB (peak) per sub-box, so 100,000
# take about 4 s and 100 MB per bound, and a design computes one per fixed-point iteration.
# The circle's default is 1,728 sub-boxes, the envelope's 6,912 (32 cells x 216);
# subdivisions = 4 (1,048,576) ran for minutes, 10 asked for 74.5 GiB at once.
MAX_REMAINDER_BOXES = 100_000
REMAINDER_SECONDS_PER_BOX = 4e-5
REMAINDER_BYTES_PER_BOX = 1_000
# Each envelope cell encloses the ZOH model on its own grid: about 65 ms a cell (measured:
# the default 4 x 8 cells in 2.7 s, 16 x 16 in 16 s).
MAX_ENVELOPE_CELLS = 256
ENVELOPE_SECONDS_PER_CELL = 0.065
# The loops of the set computations stop when they settle; this bounds their caps.
MAX_SET_ITERATIONS = 10_000
# The invariant feasible set of a certified tube's QP (rlmpc.sets.terminal) solves linear
# programs over the QP's polytope P = {(e, eta)}: some hundred per projection, up to 20
# projections, so its time is the LPs' count times their size. Measured (loaded machine):
# the paper's Np = 15, N = [2, 2] (1,204 entries) 593 LPs in 3.1 s; MPC's pulse basis at
# Np = 15 (5,676) 112 LPs in 0.8 s, at Np = 30 (20,286) in 1.9 s; N = [2, 2] at Np = 60
# (4,354) 1,439 LPs in 14 s, at Np = 100 (7,154) 20 projections in 107 s without a set;
# Np = 500 (35,154 entries) ran for more than 3 minutes. 5-10 ms an LP at these sizes.
MAX_FEASIBLE_SET_ENTRIES = 25_000
MAX_FEASIBLE_SET_LPS = 2_000


def feasible_set_entries(rows: int, variables: int, states: int = _STATES) -> int:
    """Entries of the constraint matrix of each linear program of an invariant feasible set:
    P = {(e, eta) : lower <= C eta + S e <= upper, e in R_e} written as 2 (rows + states)
    one-sided rows over states + variables columns (``rows`` the QP's two-sided rows)."""
    return 2 * (rows + states) * (states + variables)


__all__ += ["ENVELOPE_SECONDS_PER_CELL", "MAX_ENVELOPE_CELLS", "MAX_FEASIBLE_SET_ENTRIES",
            "MAX_FEASIBLE_SET_LPS", "MAX_REMAINDER_BOXES", "MAX_SET_ITERATIONS",
            "REMAINDER_BYTES_PER_BOX", "REMAINDER_SECONDS_PER_BOX", "feasible_set_entries"]

# The ZOH enclosure of an envelope's models (rlmpc.model.interval_model) evaluates two matrix
# exponentials per turn rate of its grid (the default 513; an envelope cell's 17); the
# grid bounds how many are built at once.
MAX_ENCLOSURE_GRID = 10_000

__all__ += ["MAX_ENCLOSURE_GRID"]
