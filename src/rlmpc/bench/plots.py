"""The figures of ``rlmpc bench``, drawn from ``bench.json``'s content alone.

=========================== ==============================================================
``bench_step_times.png``    each entry's step-time distribution, per scenario: the box
                            from the 25th to the 75th percentile with the median, the
                            whiskers at the 1st and 99th (log scale, microseconds)
``bench_ratios.png``        each entry's median over the floor's (the bare DAQP call from
                            Python) and over robust LMPC's, per scenario (log scale): the
                            peers on the right of 1, ours near or left of it
``bench_design.png``        the offline design's parts, each timed alone, and the totals
=========================== ==============================================================

The distributions are drawn from the percentiles each entry carries (``quantiles_s``: the
0th to the 100th), so a stored ``bench.json`` draws the same figures again. The bench has no
instruction counts per part: the figures show wall times only.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

__all__ = ["PLOT_FILES", "draw_design", "draw_ratios", "draw_step_times", "plot_writers"]

PLOT_FILES = ("bench_step_times.png", "bench_ratios.png", "bench_design.png")
_DPI = 90
_FLOOR = "daqp_call"
_OURS = "robust_lmpc"


def _plt() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _horizontal() -> dict[str, Any]:
    """bxp's keyword for horizontal boxes: ``orientation`` from Matplotlib 3.10 on (``vert``
    is deprecated there), ``vert=False`` before."""
    import matplotlib

    major, minor = (int(part) for part in matplotlib.__version__.split(".")[:2])
    return {"orientation": "horizontal"} if (major, minor) >= (3, 10) else {"vert": False}


def _colour(name: str) -> str:
    """Ours blue, the floor grey, the peers orange."""
    if name.startswith("daqp"):
        return "tab:gray"
    if name.startswith(("cvxpy", "qpsolvers", "do_mpc")):
        return "tab:orange"
    return "tab:blue"


def _scenarios(content: dict[str, Any]) -> list[tuple[str, dict[str, Any]]]:
    return list(content["scenarios"].items())


def draw_step_times(content: dict[str, Any], path: Path) -> None:
    """``bench_step_times.png`` (module docstring) into ``path``."""
    plt = _plt()
    scenarios = _scenarios(content)
    fig, axes = plt.subplots(1, len(scenarios), figsize=(5.4 * len(scenarios), 5.2),
                             sharex=True)
    axes = [axes] if len(scenarios) == 1 else list(axes)
    for ax, (name, scenario) in zip(axes, scenarios):
        entries = list(scenario["entries"].items())
        stats = []
        for entry_name, entry in entries:
            q = [1e6 * v for v in entry["quantiles_s"]]  # q[i]: the i-th percentile, us
            stats.append({"label": entry_name, "med": q[50], "q1": q[25], "q3": q[75],
                          "whislo": q[1], "whishi": q[99], "fliers": []})
        boxes = ax.bxp(stats, showfliers=False, patch_artist=True, widths=0.6,
                       medianprops={"color": "k"}, **_horizontal())
        for patch, (entry_name, _) in zip(boxes["boxes"], entries):
            patch.set_facecolor(_colour(entry_name))
            patch.set_alpha(0.6)
        ax.set_xscale("log")
        ax.invert_yaxis()
        ax.set_title(f"{name}", fontsize=10)
        ax.set_xlabel("step time (us), log scale")
        ax.grid(alpha=0.3, axis="x", which="both")
        ax.tick_params(labelsize=7)
    fig.suptitle("Controller step times: box 25-75 %, median, whiskers 1-99 % "
                 "(blue: ours, grey: DAQP alone, orange: peers)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=_DPI, format="png")
    plt.close(fig)


def draw_ratios(content: dict[str, Any], path: Path) -> None:
    """``bench_ratios.png`` (module docstring) into ``path``."""
    plt = _plt()
    scenarios = _scenarios(content)
    fig, axes = plt.subplots(2, len(scenarios), figsize=(5.4 * len(scenarios), 8.0),
                             squeeze=False)
    for column, (name, scenario) in enumerate(scenarios):
        entries = scenario["entries"]
        for row, (against, what) in enumerate(((_FLOOR, "the bare DAQP call (floor)"),
                                               (_OURS, "robust LMPC (ours)"))):
            ax = axes[row][column]
            names = [n for n in entries if n != against]
            ratios = [entries[n]["median_s"] / entries[against]["median_s"] for n in names]
            ax.barh(names, ratios, color=[_colour(n) for n in names], alpha=0.7)
            ax.axvline(1.0, color="k", lw=1.0)
            for y, value in enumerate(ratios):
                ax.annotate(f"{value:,.2f}", (value, y), xytext=(3, 0),
                            textcoords="offset points", va="center", fontsize=7)
            ax.set_xscale("log")
            ax.invert_yaxis()
            ax.set_title(f"{name}: median / {what}", fontsize=8)
            ax.grid(alpha=0.3, axis="x", which="both")
            ax.tick_params(labelsize=7)
    fig.suptitle("Median step-time ratios within the run (log scale; 1 = as fast)",
                 fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=_DPI, format="png")
    plt.close(fig)


_DESIGN_PARTS = (("lqr_ms", "LQR (DARE, checks)"),
                 ("tube_ms", "tube (mRPI, certificate, tightening)"),
                 ("mrpi_ms", "  of which the mRPI"), ("followers_ms", "4 QPs + DAQP models"),
                 ("gauge_directions_ms", "Z's gauge directions"),
                 ("facet_normals_ms", "  of which Z's facet normals"),
                 ("membership_ms", "tube membership"),
                 ("design_value_ms", "design value (with Z's gauge)"),
                 ("native_build_ms", "C step set-up"),
                 ("total_python_step_ms", "TOTAL, Python step"),
                 ("total_ms", "TOTAL (RobustLMPC)"))


def _bars(ax: Any, rows: list[tuple[str, float, bool]], target: float, what: str) -> None:
    """Horizontal bars of (label, ms, is a total) with the target as a dashed line."""
    values = [r[1] for r in rows]
    ax.barh([r[0] for r in rows], values,
            color=["tab:red" if r[2] else "tab:blue" for r in rows], alpha=0.7)
    for y, value in enumerate(values):
        ax.annotate(f"{value:.2f}", (value, y), xytext=(3, 0), textcoords="offset points",
                    va="center", fontsize=8)
    ax.axvline(target, color="k", ls="--", lw=1.0, label=f"target {target:g} ms")
    ax.set_xlim(0.0, 1.25 * max([*values, target]))
    ax.invert_yaxis()
    ax.set_xlabel("wall time (ms), median of the repeats")
    ax.set_title(what, fontsize=9)
    ax.legend(fontsize=8, loc="best")
    ax.grid(alpha=0.3, axis="x")
    ax.tick_params(labelsize=8)


def draw_design(content: dict[str, Any], path: Path) -> None:
    """``bench_design.png`` (module docstring) into ``path``: the paper design's parts and
    totals, and the figure-eight's envelope tube and whole construction."""
    plt = _plt()
    design, eight = content["design"], content["design_figure_eight"]
    rows = [(what, design[key], key.startswith("total")) for key, what in _DESIGN_PARTS
            if key in design]
    fig, (paper, trajectory) = plt.subplots(
        2, 1, figsize=(8.0, 6.4), gridspec_kw={"height_ratios": [len(rows), 2.5]})
    _bars(paper, rows, 5.0, "paper scenario: each part timed alone, and the totals (red)")
    _bars(trajectory, [("envelope tube", eight["envelope_tube_ms"], False),
                       ("TOTAL (RobustLMPC)", eight["controller_ms"], True)], 20.0,
          f"figure_eight ({eight['windows']} samples)")
    fig.suptitle("Offline design", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=_DPI, format="png")
    plt.close(fig)


def plot_writers(content: dict[str, Any]) -> dict[str, Callable[[Path], None]]:
    """File name -> a function drawing that figure of ``content`` into a given path."""
    draw = {"bench_step_times.png": draw_step_times, "bench_ratios.png": draw_ratios,
            "bench_design.png": draw_design}
    return {name: (lambda path, f=draw[name]: f(content, path)) for name in PLOT_FILES}
