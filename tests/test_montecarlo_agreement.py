"""python -m rlmpc.bench.montecarlo_agreement: on a few runs of examples/figure_eight_linear.toml
the C step's campaign figures agree with the Python step's (exit 0), and a figure moved by
one part in 10^9 in one run of the Python step's is reported as a disagreement (exit 1).
The 200-run check is the command's, not the suite's."""

from __future__ import annotations

from pathlib import Path

import pytest

from rlmpc.bench import montecarlo_agreement
from rlmpc.control.native import NATIVE_STEP
from rlmpc.studies.campaign import run_chunk

SCENARIO = str(Path(__file__).resolve().parents[1] / "examples" / "figure_eight_linear.toml")

pytestmark = pytest.mark.skipif(not NATIVE_STEP, reason="the C step is not built")


def test_the_c_and_python_campaigns_agree(capsys) -> None:
    assert montecarlo_agreement.main([SCENARIO, "--runs", "3", "--quiet"]) == 0
    out = capsys.readouterr().out
    assert "AGREE: every figure" in out and "(3 rows)" in out


def test_a_moved_figure_is_a_disagreement(monkeypatch, capsys) -> None:
    def moved(chunk, native=None):  # the Python step's first row, its RMS e_x moved by 1e-9
        out = run_chunk(chunk, native=native)
        if native is False:
            out["rows"][0]["rms_ex_m"] *= 1.0 + 1e-9
        return out

    monkeypatch.setattr(montecarlo_agreement, "run_chunk", moved)
    assert montecarlo_agreement.main([SCENARIO, "--runs", "2", "--quiet"]) == 1
    out = capsys.readouterr().out
    assert "rows[0].rms_ex_m" in out and "DISAGREE" in out


def test_a_missing_scenario_is_named() -> None:
    assert montecarlo_agreement.main(["no_such_scenario.toml", "--runs", "2"]) == 2
