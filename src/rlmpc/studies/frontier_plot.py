"""The frontier of the slip certificate: the largest certified slip interval against the size
of the region of starts (:func:`rlmpc.studies.slip_certificate.start_frontier`), as data and
as a figure.

Each start box is ``scale * base`` for the scales :data:`FRONTIER_SCALES`; its point is the
largest slip interval that has its own certificate (bisection to ``resolution``) and, above
it, the smallest refused one: the frontier lies between the two, and nothing is
interpolated. A box with nothing certified in the bracket is drawn at 0 with its refusal.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from ..model.problem import TrackingProblem
from .slip_certificate import SlipFrontier, start_frontier

__all__ = ["FRONTIER_SCALES", "draw_frontier", "frontier_data"]

FRONTIER_SCALES = (0.0, 0.5, 1.0, 2.0)  # start boxes: these multiples of the base box


def frontier_data(problem: TrackingProblem, initial_error: ArrayLike, base: Sequence[float],
                  low: float, high: float, resolution: float = 1e-3,
                  scales: Sequence[float] = FRONTIER_SCALES,
                  progress: Callable[[], None] | None = None) -> list[dict[str, Any]]:
    """One row per start box: its half-widths, the largest certified and the smallest
    refused slip interval, why it was refused, the certificates tried and their time."""
    rows = []
    for scale in scales:
        box = tuple(float(scale * b) for b in base)
        found: SlipFrontier = start_frontier(problem, initial_error, [box], low, high,  # type: ignore[list-item]
                                             resolution)[0][1]
        rows.append({
            "scale": float(scale), "start_halfwidths": list(box),
            "largest_certified": None if found.certified is None else found.certified.slip_spread,
            "smallest_refused": None if found.refused is None else found.refused[0],
            "refusal": None if found.refused is None else found.refused[1],
            "certificates_tried": len(found.tried),
            "seconds": float(sum(seconds for _, _, seconds in found.tried)),
        })
        if progress is not None:
            progress()
    return rows


def draw_frontier(rows: list[dict[str, Any]], title: str, path: Path) -> None:
    """The rows of :func:`frontier_data` as a PNG: certified (filled) and refused (open)
    slip intervals against the start box's scale, the bracket of each box shaded (nothing
    is drawn between boxes: they were not measured)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    scale = np.array([row["scale"] for row in rows])
    certified = np.array([row["largest_certified"] or 0.0 for row in rows])
    refused = np.array([np.nan if row["smallest_refused"] is None else row["smallest_refused"]
                        for row in rows])
    fig, ax = plt.subplots(figsize=(6.0, 4.0))
    ax.vlines(scale, certified, np.where(np.isnan(refused), certified, refused),
              color="tab:blue", alpha=0.3, lw=8, label="frontier lies here (per box)")
    ax.plot(scale, certified, "o", color="tab:blue", label="largest certified")
    ax.plot(scale, refused, "o", mfc="none", color="tab:red", label="smallest refused")
    base = rows[-1]["start_halfwidths"]
    top = max(rows[-1]["scale"], 1e-12)
    ax.set_xlabel("start box: scale x [" + ", ".join(f"{b / top:g}" for b in base)
                  + "] (m, m, rad half-widths)")
    ax.set_ylabel("slip interval +- delta per wheel")
    ax.set_ylim(bottom=0.0)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=120, format="png")  # the path may be a temporary name
    plt.close(fig)
