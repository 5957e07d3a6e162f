"""The site's figures, drawn from the package and committed under ``docs/figures/``.

Each figure is made by the code a reader would run (the CLI for the paper's figures and the
campaign, the Python API for the rest), never drawn by hand::

    python docs/scripts/figures.py                 # all of them, into docs/figures/
    python docs/scripts/figures.py --only paths    # some of them
    python docs/scripts/figures.py --out DIR       # elsewhere (tests/test_docs.py)

| name | files | from |
| --- | --- | --- |
| ``paths`` | ``paths.png`` | the reference of one shipped example per reference kind |
| ``paper`` | ``fig2_trajectory.png`` ... ``fig5_error_x_y.png`` | ``rlmpc paper --out DIR`` |
| ``campaign`` | ``campaign_envelope.png`` | ``rlmpc montecarlo --runs 200 --out DIR`` |
| ``certified`` | ``certified_tube.png`` | the certified tube and adversarial runs in it |
| ``bench`` | ``bench_step_times.png``, ``bench_ratios.png``, ``bench_design.png`` | the figures
  ``rlmpc bench --out DIR`` draws, from that run's ``bench.json`` kept as ``BENCH_JSON`` |
| ``frontier`` | ``frontier_circle.png``, ``frontier_eight.png`` | the frontier's rows (``rlmpc.studies.frontier_plot``), committed beside them |

Every PNG is stored as a palette image of at most ``COLOURS`` colours, at most
``MAX_BYTES`` bytes (a larger one stops the script, naming it). Files are written into a
temporary folder beside the output and moved into place only when all asked figures are
drawn: a failure leaves the committed figures as they were. About 40 s on a 2-core machine.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = ROOT / "examples"
OUT = ROOT / "docs" / "figures"
MAX_BYTES = 150_000  # per PNG: the site's pages stay light
COLOURS = 128  # palette entries per PNG
CAMPAIGN_RUNS = 200  # runs per controller in the campaign figure (about 10 s)
CERTIFIED_RUNS = 12  # adversarial laps drawn in the certified tube
# bench.json of the `rlmpc bench --out DIR` run that docs/benchmarks.md reports (a full run
# takes minutes; its figures are drawn again from it, as the command drew them)
BENCH_JSON = ROOT / "docs" / "figures" / "bench.json"
# one shipped example per reference kind: (kind, file, title)
PATH_EXAMPLES = (
    ("circle", "no_slip.toml", "circle (the paper's)"),
    ("figure_eight", "figure_eight.toml", "figure-eight"),
    ("file", "lane_change.toml", "lane change (points from a CSV)"),
    ("waypoints", "waypoints.toml", "waypoints"),
    ("random", "random_paths.toml", "random smooth paths (10 seeds)"),
)

__all__ = ["FIGURES", "MAX_BYTES", "PATH_EXAMPLES", "draw", "main"]


def _plt():  # type: ignore[no-untyped-def]
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _rlmpc(*arguments: str) -> None:
    """``rlmpc ARGUMENTS`` in this interpreter; its output is kept for a failure's message."""
    done = subprocess.run([sys.executable, "-m", "rlmpc", *arguments], capture_output=True,
                          text=True, check=False, cwd=ROOT)
    if done.returncode != 0:
        raise RuntimeError(f"rlmpc {' '.join(arguments)} failed ({done.returncode}):\n"
                           f"{done.stdout[-2000:]}{done.stderr[-2000:]}")


# --------------------------------------------------------------------------------------------
# The figures
# --------------------------------------------------------------------------------------------

def _reference_xy(scenario) -> np.ndarray:  # type: ignore[no-untyped-def]
    """The (x, y) of a scenario's reference over its run, one row per sample."""
    from rlmpc.studies import build

    reference = build.reference(scenario)
    if hasattr(reference, "poses"):  # a sampled trajectory: its own samples
        return np.asarray(reference.poses)[:, :2]
    t = scenario.ts * np.arange(build.run_steps(scenario, reference) + 1)
    return np.asarray(reference.pose(t))[:, :2]


def paths(folder: Path) -> None:
    """``paths.png``: the reference of one shipped example per kind, start and direction."""
    import rlmpc

    plt = _plt()
    fig, axes = plt.subplot_mosaic([["circle", "figure_eight", "file"],
                                    ["waypoints", "random", "random"]], figsize=(12.0, 7.0))
    for kind, name, title in PATH_EXAMPLES:
        scenario = rlmpc.load_scenario(EXAMPLES / name)
        ax = axes[kind]
        runs = ([scenario.at(point) for point in scenario.grid_points()] if kind == "random"
                else [scenario])
        for index, run in enumerate(runs):
            xy = _reference_xy(run)
            ax.plot(xy[:, 0], xy[:, 1], lw=1.2, color=f"C{index % 10}")
            ax.plot(*xy[0], "ko", ms=4)
            k = max(1, len(xy) // 12)
            ax.annotate("", xy=xy[k], xytext=xy[0],
                        arrowprops={"arrowstyle": "->", "color": "k", "lw": 1.0})
        ax.set_title(f"{title}\nexamples/{name}", fontsize=9)
        ax.set_aspect("equal")
        ax.grid(alpha=0.3)
        ax.tick_params(labelsize=8)
    for kind in ("circle", "waypoints"):
        axes[kind].set_ylabel("y (m)")
    for kind in ("waypoints", "random"):
        axes[kind].set_xlabel("x (m)")
    fig.suptitle("The shipped reference paths (start: dot, arrow: direction)", fontsize=11)
    fig.tight_layout()
    fig.savefig(folder / "paths.png", dpi=90)
    plt.close(fig)


PAPER_FILES = ("fig2_trajectory.png", "fig3_wheel_speeds.png", "fig4_error_x_theta.png",
               "fig5_error_x_y.png")


def paper(folder: Path) -> None:
    """The paper's figures 2-5 as ``rlmpc paper --out DIR`` writes them."""
    with tempfile.TemporaryDirectory() as run:
        out = Path(run) / "paper"
        _rlmpc("paper", "--out", str(out))
        for name in PAPER_FILES:
            os.replace(out / name, folder / name)


def campaign(folder: Path) -> None:
    """``campaign_envelope.png``: ``envelope.png`` of ``rlmpc montecarlo`` on the paper's
    scenario, ``CAMPAIGN_RUNS`` runs per controller."""
    with tempfile.TemporaryDirectory() as run:
        out = Path(run) / "mc"
        _rlmpc("montecarlo", "--runs", str(CAMPAIGN_RUNS), "--out", str(out), "--workers", "1")
        os.replace(out / "envelope.png", folder / "campaign_envelope.png")


def certified(folder: Path) -> None:
    """``certified_tube.png``: the certified tube Z of ``examples/certified_nonlinear.toml``
    (its projections on two planes) and the deviations e - e_bar of ``CERTIFIED_RUNS`` laps of
    robust LMPC on the exact robot, each wheel's slip at an end of its certified interval,
    drawn at random per sample (``rlmpc.studies.certified``'s bang-bang adversary)."""
    import itertools

    from matplotlib.patches import Polygon

    from rlmpc.model.error_model import pose_from_error, tracking_error
    from rlmpc.sets.zonotope import Zonotope
    from rlmpc.studies.certified import certified_controller, initial_errors

    plt = _plt()
    problem, tube, controller = certified_controller()
    model, robot = problem.model, problem.model.robot
    rng = np.random.default_rng(0)
    corners = [robot.nominal_slip + np.array(s) * tube.slip_spread
               for s in itertools.product((-1.0, 1.0), repeat=2)]
    steps = round(2 * np.pi / abs(model.reference.angular_rate) / model.ts)  # one lap
    deviations, exits = [], 0
    for e0 in initial_errors(tube, CERTIFIED_RUNS, rng):
        pose, e = pose_from_error(model.reference.pose(0.0), e0), e0.copy()
        controller.reset(e)
        for k in range(steps):
            deviations.append(e - controller.nominal)
            exits += float(tube.z.gauge(e - controller.nominal)) > 1.0 + 1e-9
            step = controller.step(e)
            pose = robot.step(pose, step.wheel_speeds, model.ts, corners[int(rng.integers(4))])
            e = tracking_error(pose, model.reference.pose((k + 1) * model.ts))
    d = np.array(deviations)
    scale = np.array([100.0, 100.0, 1.0])  # cm, cm, rad
    names = ("e_x - e_bar_x (cm)", "e_y - e_bar_y (cm)", "e_theta - e_bar_theta (rad)")
    fig, panels = plt.subplots(1, 2, figsize=(10.0, 4.6))
    for ax, (i, j) in zip(panels, ((0, 1), (0, 2))):
        section = Zonotope(tube.z.center[[i, j]] * scale[[i, j]],
                           tube.z.generators[[i, j]] * scale[[i, j], None]).vertices_2d()
        ax.add_patch(Polygon(section, closed=True, fc="tab:blue", ec="tab:blue", alpha=0.2,
                             label="certified tube Z (projection)"))
        ax.plot(d[:, i] * scale[i], d[:, j] * scale[j], ".", ms=1.5, color="k",
                label=f"e - e_bar, {CERTIFIED_RUNS} laps ({exits} outside Z)")
        ax.set_xlabel(names[i])
        ax.set_ylabel(names[j])
        ax.grid(alpha=0.3)
        ax.autoscale_view()
        ax.legend(fontsize=8, loc="upper right")
    fig.suptitle("The tube certified on the slipping robot (examples/certified_nonlinear.toml)"
                 ", adversarial slip at the ends of 0.15 +- 0.005", fontsize=10)
    fig.tight_layout()
    fig.savefig(folder / "certified_tube.png", dpi=90)
    plt.close(fig)


def bench(folder: Path) -> None:
    """The figures of ``rlmpc bench`` (:mod:`rlmpc.bench.plots`) from ``BENCH_JSON``."""
    import json

    from rlmpc.bench.plots import plot_writers

    content = json.loads(BENCH_JSON.read_text(encoding="utf-8"))
    for name, draw in plot_writers(content).items():
        draw(folder / name)


# (figure, the frontier.json of `rlmpc certify --frontier` it is drawn from, its title)
FRONTIER_DATA = (
    ("frontier_circle.png", "frontier_circle.json",
     "paper circle from e(0) = [-10 cm, -20 cm, -0.2 rad]: start box e(0) +- h"),
    ("frontier_eight.png", "frontier_eight.json",
     "examples/certified_figure_eight.toml: start box +- h at sample 0"),
)


def frontier(folder: Path) -> None:
    """``frontier_circle.png`` and ``frontier_eight.png``: the slip certificate's frontier
    (:func:`rlmpc.studies.frontier_plot.draw_frontier`) from rows measured beforehand and
    committed under docs/figures/: frontier_circle.json is the ``frontier.json`` of
    ``rlmpc certify examples/certified_paper.toml --out DIR --frontier`` (18 minutes on a
    loaded 2-core machine), frontier_eight.json the rows of
    ``frontier_data(problem, e0, (0.02, 0.02, 0.05), 0.001, 0.025, resolution=4e-3,
    scales=(0.5, 1.0, 2.0))`` on examples/certified_figure_eight.toml (25 minutes; the
    command's own scales and resolution take about an hour there)."""
    import json

    from rlmpc.studies.frontier_plot import draw_frontier

    for figure, data, title in FRONTIER_DATA:
        rows = json.loads((OUT / data).read_text())
        draw_frontier(rows, title, folder / figure)


FIGURES: dict[str, tuple[Callable[[Path], None], tuple[str, ...]]] = {
    "paths": (paths, ("paths.png",)),
    "paper": (paper, PAPER_FILES),
    "campaign": (campaign, ("campaign_envelope.png",)),
    "certified": (certified, ("certified_tube.png",)),
    "bench": (bench, ("bench_step_times.png", "bench_ratios.png", "bench_design.png")),
    "frontier": (frontier, tuple(figure for figure, _, _ in FRONTIER_DATA)),
}


# --------------------------------------------------------------------------------------------
# Writing
# --------------------------------------------------------------------------------------------

def _compact(path: Path) -> None:
    """``path`` rewritten as a palette PNG of at most ``COLOURS`` colours, checked for size."""
    from PIL import Image

    with Image.open(path) as image:
        palette = image.convert("RGB").quantize(colors=COLOURS, method=Image.Quantize.MEDIANCUT)
    palette.save(path, format="PNG", optimize=True)
    size = path.stat().st_size
    if size > MAX_BYTES:
        raise RuntimeError(f"{path.name} is {size} bytes, over MAX_BYTES = {MAX_BYTES}: draw it "
                           "smaller (figsize, dpi) or with fewer colours")


def draw(names: list[str], out: Path) -> list[Path]:
    """The figures ``names`` (keys of ``FIGURES``) drawn into ``out``; returns their files."""
    unknown = [name for name in names if name not in FIGURES]
    if unknown:
        raise ValueError(f"unknown figures {unknown}: the figures are {list(FIGURES)}")
    out.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    with tempfile.TemporaryDirectory(dir=out, prefix=".figures-") as scratch:
        for name in names:
            function, files = FIGURES[name]
            function(Path(scratch))
            for file in files:
                _compact(Path(scratch) / file)
        for name in names:  # all drawn: only now replace the committed ones
            for file in FIGURES[name][1]:
                os.replace(Path(scratch) / file, out / file)
                written.append(out / file)
    return written


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=OUT, help="folder (default: docs/figures)")
    parser.add_argument("--only", nargs="+", choices=list(FIGURES), default=list(FIGURES),
                        help="the figures to draw (default: all)")
    args = parser.parse_args(argv)
    for path in draw(args.only, args.out):
        print(f"wrote {path} ({path.stat().st_size} bytes)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
