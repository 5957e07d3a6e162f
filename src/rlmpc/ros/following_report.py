"""What ``rlmpc run`` writes for a scenario whose reference is followed as an untimed path
(``[following] untimed = true``): one :func:`~rlmpc.ros.following.follow` run per
controller (:func:`~rlmpc.ros.following.follow_poses` for ``[following] poses``),
``summary.json`` and ``fig_speed_scale.png``.

``summary.json`` holds, per controller, :meth:`FollowResult.as_dict
<rlmpc.ros.following.FollowResult.as_dict>`: ``completed`` (the end of the path reached,
not the end of the clock), ``progress`` (the fraction of its length covered),
``time_ratio`` (the time to the end over the nominal timing), ``contour_error`` (max, RMS,
m), ``speed_scale`` (min, mean), ``wheel_limit_violations``, ``acceleration_violations``,
``e_violations``, ``tube_exits``, ``samples`` per mode and the final position and heading
errors; and the scenario's plant, floor and time-scaling keys. The figure draws the speed
scale and the contour error of each controller over the path's progress.

Files are written into a staging folder inside ``out`` and moved into place only when all
exist (:func:`rlmpc.files.move_into`): a failed run leaves no half-written report.
"""

from __future__ import annotations

import json
import math
import shutil
import tempfile
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ..errors import ParameterError
from ..files import check_folder, move_into
from ..studies.campaign_spec import initial_error
from ..studies.experiment import CONTROLLERS
from ..studies.scenario import Scenario
from .following import FollowResult, follow, follow_poses
from .scaling import scenario_law

__all__ = ["FOLLOWING_FILES", "campaign_table", "following_summary", "following_table",
           "run_following", "write_following_campaign", "write_following_report"]

FOLLOWING_FILES = ("summary.json", "fig_speed_scale.png")
_TEMPORARY_PREFIX = ".rlmpc-"


def following_summary(scenario: Scenario, results: dict[str, FollowResult]) -> dict[str, object]:
    """The content of ``summary.json`` (module docstring)."""
    return {
        "following": "untimed path through the path tracker, from rest to rest",
        "plant": scenario.plant,
        "floor": {"friction": scenario.floor_friction, "ground_drag": scenario.ground_drag,
                  "chassis_mass": scenario.chassis_mass},
        "time_scaling": {"sigma_min": scenario.sigma_min, "lag": scenario.scaling_lag,
                         "slip": scenario_law(scenario).slip},  # the bound in effect
        "wheel_acceleration": scenario.wheel_acceleration,
        "controllers": {name: result.as_dict() for name, result in results.items()},
    }


def following_table(content: dict[str, object]) -> str:
    """The terminal's table of a :func:`following_summary`: one row per controller."""
    lines = [(f"{'controller':<12}{'done':>6}{'progress':>9}{'ratio':>7}{'contour max':>12}"
              f"{'rms':>8}{'sigma min':>10}{'exits':>6}{'e out':>6}{'acc viol':>9}")]
    for name, row in content["controllers"].items():  # type: ignore[attr-defined]
        lines.append(f"{name:<12}{row['completed']!s:>6}{row['progress']:>9.3f}"
                     f"{row['time_ratio'] or math.nan:>7.3f}{row['contour_error']['max']:>12.4f}"
                     f"{row['contour_error']['rms']:>8.4f}{row['speed_scale']['min']:>10.2f}"
                     f"{row['tube_exits']:>6}{row['e_violations']:>6}"
                     f"{row['acceleration_violations']!s:>9}")
    return "\n".join(lines) + "\n"


def _figure(results: dict[str, FollowResult], path: Path, ts: float) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (scale, contour) = plt.subplots(2, 1, figsize=(6.5, 5.0), sharex=True)
    timed = False  # poses that turn and reverse have no one progress: drawn over time
    for name, result in results.items():
        trace = result.trace
        along = trace[:, 0]
        if np.all(np.isnan(along)):
            along, timed = ts * np.arange(trace.shape[0]), True
        scale.plot(along, trace[:, 2], lw=1.0, label=name)
        contour.plot(along, 100.0 * trace[:, 1], lw=1.0, label=name)
    scale.set_ylabel("speed scale sigma")
    scale.set_ylim(0.0, 1.05)
    contour.set_ylabel("contour error (cm)")
    contour.set_xlabel("time (s)" if timed else "progress (fraction of the path)")
    for ax in (scale, contour):
        ax.grid(alpha=0.3)
    scale.legend(fontsize=8)
    scale.set_title("Speed scale and contour error over the path")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def write_following_report(scenario: Scenario, out: Path,
                           controllers: Sequence[str] = CONTROLLERS
                           ) -> tuple[dict[str, object], list[Path]]:
    """Follow the scenario's path with each controller and write the report into ``out``
    (module docstring); (the summary, the files written).

    Raises:
        OutputPathError: ``out`` cannot hold the files (checked before any run).
        PathRejected: the path tracker refuses the path (outside the envelope).
    """
    out = check_folder(Path(out), FOLLOWING_FILES, "--out")
    run = follow if scenario.poses is None else follow_poses
    results = {name: run(scenario, controller=name, initial_error=scenario.initial_error)
               for name in controllers}
    content = following_summary(scenario, results)
    out.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=_TEMPORARY_PREFIX, suffix=".tmp", dir=out))
    try:
        (staging / "summary.json").write_text(json.dumps(content, indent=2) + "\n")
        _figure(results, staging / "fig_speed_scale.png", scenario.ts)
        written = [move_into(staging / name, out / name, "the report file")
                   for name in FOLLOWING_FILES]
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return content, written


def write_following_campaign(scenario: Scenario, out: Path, runs: int,
                             controllers: Sequence[str], seed: int | None = None
                             ) -> tuple[dict[str, object], list[Path]]:
    """``rlmpc montecarlo`` for a followed path: ``runs`` runs per grid point and controller
    (e(0) drawn in the ``[campaign]`` box per run when it has one, with the campaign seed,
    else the scenario's), and ``summary.json`` with, per grid point and controller, the
    runs completed and the worst of each figure (time ratio, contour error, speed scale,
    violations, tube exits, samples outside E) and every run's row.

    Raises:
        OutputPathError: ``out`` cannot hold summary.json (checked before any run).
        ParameterError: runs below 1 or an unknown controller.
    """
    out = check_folder(Path(out), ("summary.json",), "--out")
    if isinstance(runs, bool) or not isinstance(runs, int) or runs < 1:
        raise ParameterError(f"runs must be a whole number >= 1, got {runs!r}")
    unknown = [name for name in controllers if name not in CONTROLLERS]
    if unknown or not controllers:
        raise ParameterError(f"controllers must be some of {', '.join(CONTROLLERS)}, got "
                             f"{', '.join(controllers) or 'none'}")
    campaign_seed = scenario.campaign_seed if seed is None else seed
    run = follow if scenario.poses is None else follow_poses
    points = []
    for point in scenario.grid_points():
        at = scenario.at(point)
        rows = {name: [run(at, controller=name, initial_error=(
                    initial_error(at, campaign_seed, r) if at.initial_error_low is not None
                    else at.initial_error)).as_dict() for r in range(runs)]
                for name in controllers}
        points.append({"point": point, "controllers": {
            name: _worst(results) | {"runs": results} for name, results in rows.items()}})
    content = {"campaign": {"runs": runs, "seed": campaign_seed, "points": len(points),
                            "controllers": list(controllers)},
               "following": following_summary(scenario, {})["following"],
               "points": points}
    out.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=_TEMPORARY_PREFIX, suffix=".tmp", dir=out))
    try:
        (staging / "summary.json").write_text(json.dumps(content, indent=2) + "\n")
        written = [move_into(staging / "summary.json", out / "summary.json", "the report file")]
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return content, written


def _worst(results: list[dict[str, object]]) -> dict[str, object]:
    """The runs completed and the worst figure of each kind over ``results``."""
    def largest(key: str, inner: str | None = None) -> float | None:
        values = [r[key] if inner is None else r[key][inner]  # type: ignore[index]
                  for r in results]
        values = [v for v in values if v is not None]
        return max(values) if values else None  # type: ignore[type-var]

    return {"completed": sum(bool(r["completed"]) for r in results),
            "time_ratio_max": largest("time_ratio"),
            "contour_error_max": largest("contour_error", "max"),
            "speed_scale_min": min(r["speed_scale"]["min"] for r in results),  # type: ignore[index]
            "wheel_limit_violations": sum(r["wheel_limit_violations"] for r in results),  # type: ignore[misc]
            "acceleration_violations": largest("acceleration_violations"),
            "tube_exits": sum(r["tube_exits"] for r in results),  # type: ignore[misc]
            "e_violations": sum(r["e_violations"] for r in results)}  # type: ignore[misc]


def campaign_table(content: dict[str, object]) -> str:
    """The terminal's table of a :func:`write_following_campaign` summary."""
    lines = [(f"{'grid point':<36}{'controller':<12}{'done':>6}{'ratio max':>10}"
              f"{'contour max':>12}{'sigma min':>10}{'exits':>6}{'e out':>6}{'acc':>5}")]
    runs = content["campaign"]["runs"]  # type: ignore[index]
    for entry in content["points"]:  # type: ignore[attr-defined]
        where = ", ".join(f"{k} {v:g}" for k, v in entry["point"].items()) or "-"
        for name, c in entry["controllers"].items():
            ratio = math.nan if c["time_ratio_max"] is None else c["time_ratio_max"]
            lines.append(f"{where:<36}{name:<12}{c['completed']:>3}/{runs:<2}{ratio:>10.3f}"
                         f"{c['contour_error_max']:>12.4f}{c['speed_scale_min']:>10.2f}"
                         f"{c['tube_exits']:>6}{c['e_violations']:>6}"
                         f"{c['acceleration_violations']!s:>5}")
    return "\n".join(lines) + "\n"


def run_following(scenario: Scenario, out: Path,
                  campaign: tuple[int, Sequence[str], int | None] | None = None) -> int:
    """``rlmpc run`` (``campaign`` None) or ``rlmpc montecarlo`` (runs, controllers, seed)
    of a followed path: the report written into ``out``, its table and files printed;
    the exit code 0 (errors are raised, as :func:`write_following_report`'s)."""
    if campaign is None:
        content, written = write_following_report(scenario, out)
        table = following_table(content)
    else:
        content, written = write_following_campaign(scenario, out, *campaign)
        table = campaign_table(content)
    print(table + "wrote:\n" + "".join(f"  {path}\n" for path in written), end="")
    return 0
