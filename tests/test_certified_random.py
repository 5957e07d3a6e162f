"""The random-search adversary of rlmpc.studies.certified: its candidates drawn in bulk are
the reference's per-sample draws, and the certified circle's campaign (every adversary, in
C) leaves its tube nowhere. C against the Python reference: tests/test_slip_runs.py."""

from __future__ import annotations

import numpy as np
import pytest

from rlmpc.studies.certified import campaign, certified_controller
from rlmpc.studies.slip_runs import SEARCH, SEARCH_SAMPLES, search_options


def test_bulk_candidates_are_the_per_sample_draws() -> None:
    spread = np.array([0.01, 0.02])
    nominal = np.array([0.15, 0.1])
    one, bulk = np.random.default_rng(12), np.random.default_rng(12)
    each = [[nominal + one.uniform(-spread, spread, 2) for _ in range(SEARCH_SAMPLES)]
            for _ in range(50)]
    choices, options = search_options(bulk, 50, nominal, spread)
    np.testing.assert_array_equal(options, np.array(each))
    assert np.all(choices == SEARCH)
    assert np.all(np.abs(options - nominal) <= spread)  # inside the slip box
    assert one.random() == bulk.random()  # the generator is left in the same state


def test_the_certified_circle_campaign_has_no_exits() -> None:
    if not certified_controller()[2].native:
        pytest.skip("the C step is not built")
    result = campaign(40, seed=1, progress=False)
    assert set(result) == {"bang_bang", "greedy", "random_search"}
    for mode, counts in result.items():
        assert counts.runs == 40 and counts.steps == 40 * 160, mode
        assert counts.exits == 0 and counts.violations == 0, mode
        assert counts.qp_failures == 0 and counts.fallbacks == 0, mode
        assert 0.1 < counts.max_gauge <= 1.0 + 1e-9, mode  # inside, not trivially
