"""Figures 2-5 of the paper, drawn with matplotlib's non-interactive Agg backend."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.patches import Polygon

from .._checks import FloatArray
from ..sets.zonotope import Zonotope
from .experiment import LABELS, ExperimentResult

__all__ = ["draw_campaign_figures", "draw_figures"]

_COLOURS = {"lmpc": "tab:orange", "robust_lmpc": "tab:blue", "mpc": "tab:green",
            "tube_mpc": "tab:purple", "certified": "tab:red"}
_TUBE_EVERY = 4  # draw a tube cross-section every this many samples


def draw_figures(experiment: ExperimentResult, folder: Path) -> None:
    """Write fig2_trajectory, fig3_wheel_speeds, fig4_error_x_theta, fig5_error_x_y (PNG)."""
    _trajectory(experiment, folder / "fig2_trajectory.png")
    _wheel_speeds(experiment, folder / "fig3_wheel_speeds.png")
    _error_plane(experiment, (0, 2), folder / "fig4_error_x_theta.png")
    _error_plane(experiment, (0, 1), folder / "fig5_error_x_y.png")


def _trajectory(experiment: ExperimentResult, path: Path) -> None:
    fig, ax = plt.subplots(figsize=(6.5, 6.0))
    any_result = next(iter(experiment.results.values()))
    ax.plot(any_result.reference[:, 0], any_result.reference[:, 1], "k--", lw=1.2,
            label="reference")
    for name, result in experiment.results.items():
        ax.plot(result.pose[:, 0], result.pose[:, 1], color=_COLOURS[name], lw=1.0,
                label=f"{LABELS[name]} ({experiment.decision_variables[name]} vars)")
    ax.plot(*any_result.pose[0, :2], "ko", ms=4, label="start")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_aspect("equal")
    ax.grid(alpha=0.3)
    # the circle's centre is empty; any other path may cross anywhere inside its box (the
    # figure-eight at its centre), so its legend goes below the axes
    if experiment.problem.model.time_varying:
        ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.16), ncol=3, fontsize=8)
    else:
        ax.legend(loc="center", fontsize=8)
    ax.set_title(f"Fig. 2: trajectory tracking ({experiment.config.plant} plant)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _wheel_speeds(experiment: ExperimentResult, path: Path) -> None:
    low, high = experiment.problem.wheel_speed_bounds
    fig, axes = plt.subplots(2, 1, figsize=(7.5, 5.5), sharex=True)
    for wheel, ax in enumerate(axes):
        for name in ("lmpc", "robust_lmpc"):
            result = experiment.results[name]
            ax.step(result.time[:-1], result.wheel_speeds[:, wheel], where="post",
                    color=_COLOURS[name], lw=1.0, label=LABELS[name])
        for bound in (low, high):
            ax.axhline(bound, color="r", ls="--", lw=1.0)
        ax.set_ylabel(f"w_{'lr'[wheel]} (rad/s)")
        ax.set_ylim(low - 2.0, high + 2.0)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8, loc="lower right")
    axes[0].set_title("Fig. 3: total wheel speeds with their limits (red)")
    axes[1].set_xlabel("t (s)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _projected_vertices(z: Zonotope, axes: tuple[int, int]) -> FloatArray:
    return Zonotope(z.center[list(axes)], z.generators[list(axes)]).vertices_2d()


def _error_plane(experiment: ExperimentResult, axes: tuple[int, int], path: Path) -> None:
    names = {0: "e_x (m)", 1: "e_y (m)", 2: "e_theta (rad)"}
    section = _projected_vertices(experiment.tube.z, axes)
    fig, panels = plt.subplots(1, 2, figsize=(11.0, 5.0), sharex=True, sharey=True)
    for ax, name in zip(panels, ("lmpc", "robust_lmpc")):
        result = experiment.results[name]
        if result.nominal is not None:
            for k in range(0, result.nominal.shape[0], _TUBE_EVERY):
                centre = result.nominal[k, list(axes)]
                ax.add_patch(Polygon(section + centre, closed=True, fc="tab:gray", ec="none",
                                     alpha=0.25))
            ax.plot(result.nominal[:, axes[0]], result.nominal[:, axes[1]], color="k", lw=0.8,
                    ls=":", label="tube centre")
        ax.plot(result.error[:, axes[0]], result.error[:, axes[1]], color=_COLOURS[name],
                lw=1.0, marker=".", ms=2.5, label="error")
        if result.in_tube is not None and np.any(~result.in_tube):
            out = ~result.in_tube
            ax.plot(result.error[out, axes[0]], result.error[out, axes[1]], "rx", ms=4,
                    label=f"outside tube ({int(out.sum())})")
        ax.set_title(f"{LABELS[name]}: tube e_bar + Z (grey)")
        ax.set_xlabel(names[axes[0]])
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    panels[0].set_ylabel(names[axes[1]])
    number = 4 if axes == (0, 2) else 5
    fig.suptitle(f"Fig. {number}: error in the ({names[axes[0]]}, {names[axes[1]]}) plane")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


_COMPONENT_NAMES = ("e_x (m)", "e_y (m)", "e_theta (rad)")
_FINAL_COLUMNS = ("final_ex_m", "final_ey_m", "final_etheta_rad")


def draw_campaign_figures(
    envelopes: dict[str, list[FloatArray]], halfwidths: Sequence[FloatArray],
    columns: dict[str, Any], ts: float, folder: Path,
    replace_into: Callable[[Path, Callable[[Path], object]], None],
) -> list[Path]:
    """envelope.png and final_errors.png of a campaign; each written then renamed.

    ``envelopes[name]`` holds, per sample and component, the min and max over all runs of
    e and of e - e_bar; the tube is Z's half-width (Z is symmetric about 0, so
    e - e_bar in Z implies |e_i - e_bar_i| <= h_Z(e_i)).
    """
    envelope, final = folder / "envelope.png", folder / "final_errors.png"
    widest = np.max(np.array(halfwidths), axis=0)
    fig, axes = plt.subplots(3, 2, figsize=(11.0, 8.0), sharex=True)
    # robust controllers last, so that their (narrower) envelope is drawn on top
    order = sorted(envelopes, key=lambda name: name in ("robust_lmpc", "tube_mpc"))
    for name in order:
        lo_e, hi_e, lo_d, hi_d = envelopes[name]
        t = ts * np.arange(lo_e.shape[0])
        colour = _COLOURS[name]
        for i in range(3):
            for ax, lo, hi in ((axes[i, 0], lo_e, hi_e), (axes[i, 1], lo_d, hi_d)):
                ax.fill_between(t, lo[:, i], hi[:, i], color=colour, alpha=0.2, lw=0.0)
                ax.plot(t, lo[:, i], color=colour, lw=0.9, label=LABELS[name])
                ax.plot(t, hi[:, i], color=colour, lw=0.9)
    for i in range(3):
        for sign in (-1.0, 1.0):
            axes[i, 1].axhline(sign * widest[i], color="k", ls="--", lw=1.0,
                               label="Z half-width" if sign > 0 else None)
        axes[i, 0].set_ylabel(_COMPONENT_NAMES[i])
        for ax in axes[i]:
            ax.grid(alpha=0.3)
    axes[0, 0].set_title("error e: min-max envelope over all runs")
    axes[0, 1].set_title("e - e_bar against the tube Z")
    axes[0, 0].legend(fontsize=8)
    axes[0, 1].legend(fontsize=8)
    for ax in axes[2]:
        ax.set_xlabel("t (s)")
    fig.tight_layout()
    replace_into(envelope, lambda p: fig.savefig(p, dpi=110, format="png"))
    plt.close(fig)

    names = np.asarray(columns["controller"])
    fig, axes = plt.subplots(1, 3, figsize=(12.0, 3.8))
    for i, (ax, key) in enumerate(zip(axes, _FINAL_COLUMNS)):
        values = np.asarray(columns[key])
        bins = np.linspace(values.min(), values.max(), 41) if values.max() > values.min() else 10
        for name in envelopes:
            ax.hist(values[names == name], bins=bins, color=_COLOURS[name], alpha=0.5,
                    label=LABELS[name])
        ax.set_xlabel(f"final {_COMPONENT_NAMES[i]}")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("runs")
    axes[0].legend(fontsize=8)
    fig.suptitle(f"distribution of the final error over {int(np.sum(names == names[0]))} "
                 "runs per controller")
    fig.tight_layout()
    replace_into(final, lambda p: fig.savefig(p, dpi=110, format="png"))
    plt.close(fig)
    return [envelope, final]
