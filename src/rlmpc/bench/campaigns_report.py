"""The campaigns' rows of ``rlmpc bench --campaigns``: their section of ``bench.md`` and their
targets (:mod:`rlmpc.bench.campaigns` measures them)."""

from __future__ import annotations

from typing import Any

__all__ = ["CERTIFIED_BOUNDS", "MONTECARLO_BOUND", "campaign_targets", "campaigns_markdown"]

MONTECARLO_BOUND = 30.0  # s, the whole command
AGREEMENT_BOUND = 1e-12  # every figure's absolute difference, C step against Python step
CERTIFIED_BOUNDS = {"circle": 10.0, "eight": 30.0, "eight_lap": None}  # s of one adversary's runs
_TITLES = {"circle": "certified circle", "eight": "certified eight",
           "eight_lap": "certified eight, whole laps"}


def _row(what: str, value: float | None, bound: float | None, met: bool | None = None
         ) -> dict[str, Any]:
    """A target (``<= bound``; ``met`` from the value unless given) or, without a bound, a
    figure only reported."""
    if bound is None:
        return {"target": what, "measured": value, "bound": "reported", "met": None}
    if met is None and value is not None:
        met = value <= bound
    return {"target": what, "measured": value, "bound": f"<= {bound:g}", "met": met}


def campaign_targets(campaigns: dict[str, Any]) -> list[dict[str, Any]]:
    """The rows of the targets table (``bench.json`` ``targets``) for ``campaigns``."""
    mc, compared = campaigns["montecarlo"], campaigns["agreement"]
    rows = [
        _row(f"{mc['command']}, whole command (s)", mc["wall_s"], MONTECARLO_BOUND),
        _row(f"{mc['command']}, CPU of the command and its workers (s)", mc["cpu_s"], None),
        # met: every count equal and every float within the bound (not bit for bit)
        _row(f"Monte Carlo figures, C step vs Python step, {compared['runs']} runs: largest "
             "absolute difference", compared["largest_difference"], AGREEMENT_BOUND,
             bool(compared["within_absolute"])),
        _row(f"Monte Carlo figures, C step vs Python step, {compared['runs']} runs: largest "
             "relative difference", compared["largest_relative_difference"], None),
    ]
    for name, block in campaigns["certified"].items():
        for adversary, figures in block["adversaries"].items():
            rows.append(_row(f"{_TITLES[name]}, {block['runs']:,} runs x {block['steps']:,} "
                             f"steps, {adversary}: the runs in C (s)", figures["C"]["wall_s"],
                             CERTIFIED_BOUNDS[name]))
    return rows


def campaigns_markdown(campaigns: dict[str, Any]) -> list[str]:
    """The lines of ``bench.md``'s section on the campaigns."""
    mc, compared = campaigns["montecarlo"], campaigns["agreement"]
    lines = ["## Campaigns", "",
             (f"- `{mc['command']}` (`rlmpc/scenarios/figure_eight_linear.toml` = "
              f"`examples/figure_eight_linear.toml`), the whole command: {mc['wall_s']:.1f} s "
              f"wall clock, {mc['cpu_s']:.1f} s CPU with its workers, {mc['rows']:,} runs of "
              f"{mc['steps']} steps ({mc['campaign_wall_s']:.1f} s in the campaign itself); "
              f"tube exits {mc['tube_exits']} (in {mc['runs_with_tube_exits']} runs), "
              f"violations {mc['violations']}, QP failures {mc['qp_failures']}, fallbacks "
              f"{mc['fallbacks']}, largest tube gauge {mc['max_tube_gauge']:.6f}")]
    if compared["names_match"]:
        verdict = ("every count equal and every float within 1e-12 (equal to 1e-12, "
                   f"{compared['bit_identical']:,} of them bit for bit)"
                   if compared["within_absolute"] else
                   "NOT every figure within 1e-12")
        lines.append(
            f"- its first {compared['runs']} runs with the C step against the Python step: "
            f"{compared['figures_compared']:,} figures compared (each run's, the summary's, "
            f"the envelopes'), {verdict}; largest absolute difference "
            f"{compared['largest_difference']:.3g} "
            f"(`{compared['largest_difference_figure'] or 'none'}`), largest relative "
            f"{compared['largest_relative_difference']:.3g}; "
            f"{compared['disagreements']} beyond the tolerance {compared['tolerance']}; "
            f"C step {compared['c_step_s']:.1f} s, Python step {compared['python_step_s']:.1f} s")
    else:
        lines.append(f"- the C step's and the Python step's figures DIFFER in name "
                     f"({', '.join(compared['mismatched'])}): nothing compared")
    lines += ["", ("Certified campaigns on the exact slipping robot, per adversary (the runs "
                   "in C; the design is timed apart, once per campaign, and the eight's whole "
                   "laps share the eight's):"), "",
              ("| campaign | design (s) | adversary | runs x steps | runs (s) | CPU (s) | exits "
               "| violations | QP failures | fallbacks | terminal exits | max gauge |"),
              "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for name, block in campaigns["certified"].items():
        for adversary, figures in block["adversaries"].items():
            c = figures["C"]
            shared = name == "eight_lap" and "eight" in campaigns["certified"]
            design = "shared" if shared else f"{block['design_s']:.1f}"
            lines.append(f"| {_TITLES[name]} | {design} | {adversary} | {block['runs']:,} x "
                         f"{block['steps']:,} | {c['wall_s']:.2f} | {c['cpu_s']:.2f} | "
                         f"{c['exits']} | {c['violations']} | {c['qp_failures']} | "
                         f"{c['fallbacks']} | {c['terminal_exits']} | {c['max_gauge']:.6f} |")
    return [*lines, ""]
