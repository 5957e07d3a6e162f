"""A Monte Carlo chunk of examples/figure_eight_linear.toml (rlmpc montecarlo's unit of work)
gives the same figures with the native step, the whole closed loop and the tube gauge in C,
as with the Python step: every row's counts identical (tube exits, violations, QP failures,
fallbacks, saturated samples, recoveries, samples), its error figures, worst gauge and
wheel speed to 1e-10, and the error envelopes too. Six runs of the whole 300-sample eight:
the Python step condenses each window in NumPy (about 2 s a run here), so a 200-run subset
would take minutes."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from rlmpc.control.native import NATIVE_STEP
from rlmpc.studies import campaign
from rlmpc.studies.campaign_rows import TIMING_COLUMNS
from rlmpc.studies.campaign_spec import Chunk
from rlmpc.studies.scenario import load_scenario

SCENARIO = Path(__file__).resolve().parents[1] / "examples" / "figure_eight_linear.toml"
RUNS = 6
BUILD = campaign.build_controller


def chunk_with(native: bool, monkeypatch: pytest.MonkeyPatch) -> dict:
    monkeypatch.setattr(campaign, "build_controller",
                        lambda *args, **kwargs: BUILD(*args, **{**kwargs, "native": native}))
    monkeypatch.setattr(campaign, "_CACHE", {})
    scenario = load_scenario(SCENARIO)
    out = campaign.run_chunk(Chunk(0, 0, scenario, 0, RUNS, ("robust_lmpc",), 0))
    item = next(iter(campaign._CACHE.values()))
    assert item.controller.native is native
    return out


@pytest.mark.skipif(not NATIVE_STEP, reason="the C step is not built")
def test_the_native_chunk_has_the_python_chunks_figures(monkeypatch) -> None:
    python = chunk_with(False, monkeypatch)
    native = chunk_with(True, monkeypatch)
    assert len(native["rows"]) == len(python["rows"]) == RUNS
    for fast, slow in zip(native["rows"], python["rows"], strict=True):
        assert fast.keys() == slow.keys()
        for key, value in slow.items():
            if key in TIMING_COLUMNS:
                continue
            if isinstance(value, float):
                assert fast[key] == pytest.approx(value, rel=1e-10, abs=1e-12, nan_ok=True), key
            else:
                assert fast[key] == value, key
    assert native["rows"][0]["max_tube_gauge"] > 0.1  # the gauge was taken
    for name, arrays in python["envelopes"].items():
        for fast, slow in zip(native["envelopes"][name], arrays, strict=True):
            np.testing.assert_allclose(fast, slow, rtol=1e-10, atol=1e-12)
