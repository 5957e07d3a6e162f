"""The targets of ``rlmpc bench`` with their measured values (``bench.json`` ``targets``)."""

from __future__ import annotations

from typing import Any

from .campaigns_report import campaign_targets

__all__ = ["targets"]


def targets(content: dict[str, Any]) -> list[dict[str, Any]]:
    """Each row: what, measured, and a bound (``<=`` / ``>=``) or None for a figure that is
    only reported (its ``met`` is None)."""
    scenarios = content["scenarios"]
    paper, stress, eight = scenarios["paper"], scenarios["stress"], scenarios["figure_eight"]
    ours = paper["entries"]["robust_lmpc"]
    pair = content["exported_stress"]
    robust_stress = content["exported_stress_robust"]
    rows: list[tuple[str, float | None, str, float | None]] = [
        ("robust LMPC paper median (us)", 1e6 * ours["median_s"], "<=", 20.0),
        ("robust LMPC paper p99 (us)", 1e6 * ours["p99_s"], "<=", 50.0),
        ("robust LMPC stress median (us)",
         1e6 * stress["entries"]["robust_lmpc"]["median_s"], "<=", 30.0),
        ("paper 0.052 s / our median (cross-machine)",
         paper["ratios"]["paper_over_ours"]["value"], ">=", 2600.0),
        ("robust LMPC (native step) / bare DAQP call from Python, paper",
         paper["ratios"]["ours_over_floor"]["robust_lmpc/daqp_call"], "<=", 1.0),
        ("robust LMPC (native step) / bare DAQP call from Python, stress",
         stress["ratios"]["ours_over_floor"]["robust_lmpc/daqp_call"], "<=", 1.0),
        ("robust LMPC Python step / native step, paper",
         paper["ratios"]["python_over_native"]["robust_lmpc"], "", None),
        ("exported C step in a C loop / DAQP update + solve in a C loop, paper",
         (content["exported"]["median_step_s"] / content["floor_c"]["update_solve_s"])
         if "median_step_s" in content["exported"] and "update_solve_s" in content["floor_c"]
         else None, "<=", 3.0),
        ("exported C step in a C loop / DAQP update + solve in a C loop, stress",
         (robust_stress["median_step_s"] / content["floor_c_stress"]["update_solve_s"])
         if "median_step_s" in robust_stress and "update_solve_s" in content["floor_c_stress"]
         else None, "<=", 3.0),
        ("exported C step in a C loop / DAQP's own timer (no LDP update), paper",
         (content["exported"]["median_step_s"] / paper["entries"]["daqp_inside"]["median_s"])
         if "median_step_s" in content["exported"] else None, "", None),
        ("LMPC speed-up over standard MPC (native step), stress",
         stress["ratios"]["mpc_over_lmpc"], ">=", 2.0),
        ("LMPC speed-up over standard MPC (exported C step in a C loop), stress",
         pair.get("mpc_over_lmpc"), ">=", 3.0),
        ("exported LMPC step in a C loop, stress (us)",
         1e6 * pair["lmpc_median_step_s"] if "lmpc_median_step_s" in pair else None, "", None),
        ("exported standard MPC step in a C loop, stress (us)",
         1e6 * pair["mpc_median_step_s"] if "mpc_median_step_s" in pair else None, "", None),
        ("robust LMPC with slip estimation / robust LMPC, paper",
         paper["ratios"]["estimating_over_robust_lmpc"], "<=", 1.5),
        ("robust LMPC with slip estimation / robust LMPC, stress",
         stress["ratios"]["estimating_over_robust_lmpc"], "<=", 1.5),
        ("offline design (ms)", content["design"]["total_ms"], "<=", 5.0),
        ("robust LMPC figure_eight median / paper median",
         eight["entries"]["robust_lmpc"]["median_s"] / ours["median_s"], "<=", 1.5),
        ("envelope tube design, figure_eight (ms)",
         content["design_figure_eight"]["envelope_tube_ms"], "<=", 100.0),
        ("RobustLMPC construction, figure_eight (ms)",
         content["design_figure_eight"]["controller_ms"], "<=", 20.0),
        ("closed-loop simulation (steps/s)",
         content["simulation"]["steps_per_s_median"], ">=", 200_000.0),
    ]
    for name, scenario in scenarios.items():
        peers = scenario["ratios"]["peer_over_ours"]
        if "cvxpy_robust_lmpc" in peers:
            rows.append((f"CVXPY / ours, {name}", peers["cvxpy_robust_lmpc"], ">=", 1000.0))
        if "do_mpc_nmpc" in peers:
            rows.append((f"do-mpc / ours, {name}", peers["do_mpc_nmpc"], ">=", 3000.0))
    out = []
    for what, value, sense, bound in rows:
        if bound is None:  # reported, not a target
            out.append({"target": what, "measured": value, "bound": "reported", "met": None})
            continue
        met = None if value is None else (value <= bound if sense == "<=" else value >= bound)
        out.append({"target": what, "measured": value, "bound": f"{sense} {bound:g}",
                    "met": met})
    if "campaigns" in content:  # rlmpc bench --campaigns
        out += campaign_targets(content["campaigns"])
    return out
