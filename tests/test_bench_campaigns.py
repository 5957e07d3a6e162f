"""`rlmpc bench --quick --campaigns`: the campaigns block of bench.json, its rows in bench.md,
and what the campaigns must show whatever their size: the C step's Monte Carlo figures equal
the Python step's to 1e-12, and no run of the tube-certified campaigns leaves its tube or
breaks a constraint. No timing is asserted (the bench prints the times)."""

from __future__ import annotations

import json
from importlib import resources
from pathlib import Path

import pytest

from rlmpc.bench import campaigns, montecarlo_agreement
from rlmpc.bench.campaigns import MONTECARLO_SCENARIO, QUICK_CAMPAIGNS
from rlmpc.errors import CampaignError
from rlmpc.bench.report import measured_text
from rlmpc.cli import main
from rlmpc.control.native import NATIVE_STEP
from rlmpc.studies.campaign import run_chunk
from rlmpc.studies.campaign_spec import CampaignSpec
from rlmpc.studies.certified import EIGHT_LAP
from rlmpc.studies.scenario import load_scenario
from rlmpc.studies.slip_runs import ADVERSARIES

pytestmark = pytest.mark.skipif(not NATIVE_STEP, reason="the C step is not built")


@pytest.fixture(scope="module")
def campaigns_bench(tmp_path_factory):
    out = tmp_path_factory.mktemp("bench") / "results"
    assert main(["bench", "--quick", "--no-peers", "--campaigns", "--lap-runs", "2",
                 "--out", str(out)]) == 0
    return out, json.loads((out / "bench.json").read_text())


def test_the_monte_carlo_command_ran_its_runs_without_leaving_the_tube(campaigns_bench):
    _, content = campaigns_bench
    mc = content["campaigns"]["montecarlo"]
    assert mc["runs"] == mc["rows"] == QUICK_CAMPAIGNS.montecarlo_runs  # one point, one law
    assert mc["wall_s"] > 0 and mc["cpu_s"] > 0  # the command and its workers were timed
    # the linear model with d in D: the tube's guarantee, exact in every run
    assert mc["tube_exits"] == mc["violations"] == mc["qp_failures"] == mc["fallbacks"] == 0
    assert mc["max_tube_gauge"] <= 1.0


def test_the_c_step_figures_equal_the_python_step_figures_to_1e12(campaigns_bench):
    _, content = campaigns_bench
    compared = content["campaigns"]["agreement"]
    assert compared["names_match"] and compared["runs"] == QUICK_CAMPAIGNS.agreement_runs
    assert compared["rows"] == compared["runs"]
    assert compared["figures_compared"] > 100 * compared["rows"]  # rows, summary, envelopes
    assert compared["disagreements"] == 0 and compared["agrees"]
    assert compared["within_absolute"] and compared["largest_difference"] <= 1e-12
    assert "figures" not in compared  # bench.json keeps the totals


def test_the_certified_campaigns_keep_every_run_in_its_tube(campaigns_bench):
    _, content = campaigns_bench
    blocks = content["campaigns"]["certified"]
    expected = {"circle": (QUICK_CAMPAIGNS.circle_runs, 160),
                "eight": (QUICK_CAMPAIGNS.eight_runs, QUICK_CAMPAIGNS.eight_steps),
                "eight_lap": (2, EIGHT_LAP)}  # --lap-runs 2
    assert {name: (b["runs"], b["steps"]) for name, b in blocks.items()} == expected
    assert blocks["circle"]["design_s"] > 0 and blocks["eight"]["design_s"] > 0
    for name, block in blocks.items():
        assert list(block["adversaries"]) == list(ADVERSARIES)
        for figures in block["adversaries"].values():
            c = figures["C"]
            assert (c["runs"], c["steps"]) == (block["runs"], block["runs"] * block["steps"])
            assert c["exits"] == c["violations"] == c["qp_failures"] == c["fallbacks"] == 0
            assert c["terminal_exits"] == 0 and 0 < c["max_gauge"] <= 1.0, name


def test_every_campaign_target_is_a_row_of_bench_md(campaigns_bench):
    out, content = campaigns_bench
    text = (out / "bench.md").read_text()
    assert "## Campaigns" in text and text.index("## Campaigns") < text.index("## Targets")
    rows = [t for t in content["targets"] if "C step vs Python step" in t["target"]
            or t["target"].startswith(("rlmpc montecarlo", "certified"))]
    assert len(rows) == 4 + 3 * len(ADVERSARIES)
    assert any(t["target"].startswith(f"rlmpc montecarlo {MONTECARLO_SCENARIO} --runs "
                                      f"{QUICK_CAMPAIGNS.montecarlo_runs} ")
               and t["bound"] == "<= 30" for t in rows)
    for t in rows:
        met = "-" if t["met"] is None else ("yes" if t["met"] else "NO")
        assert f"| {t['target']} | {measured_text(t['measured'])} | {t['bound']} | {met} |" in text
        assert (t["bound"] == "reported") == (t["met"] is None)
    for name, block in content["campaigns"]["certified"].items():
        for adversary, figures in block["adversaries"].items():
            assert f"| {adversary} | {block['runs']:,} x {block['steps']:,} | " \
                   f"{figures['C']['wall_s']:.2f} |" in text, name


def test_within_1e12_is_stricter_than_the_tolerance(monkeypatch) -> None:
    """A run's largest wheel speed (about 10 rad/s) moved by 5e-12 agrees to the tolerance
    1e-12 + 1e-10 |x| but is not within 1e-12: the bench's "equal to 1e-12" is that
    stricter test."""
    def moved(chunk, native=None):
        out = run_chunk(chunk, native=native)
        if native is False:
            out["rows"][0]["max_wheel_speed"] += 5e-12
        return out

    monkeypatch.setattr(montecarlo_agreement, "run_chunk", moved)
    with resources.as_file(resources.files("rlmpc") / "scenarios" / MONTECARLO_SCENARIO) as path:
        spec = CampaignSpec(load_scenario(path), 1, ("robust_lmpc",), seed=0)
        result = montecarlo_agreement.agreement(spec)
    assert result["agrees"] and not result["within_absolute"]
    assert result["largest_difference"] >= 4e-12


def test_the_package_runs_the_examples_scenario() -> None:
    """The command the bench times is the one of examples/, from the package's copy."""
    examples = Path(__file__).resolve().parents[1] / "examples" / MONTECARLO_SCENARIO
    packaged = resources.files("rlmpc") / "scenarios" / MONTECARLO_SCENARIO
    assert packaged.read_bytes() == examples.read_bytes()


def test_a_failed_monte_carlo_command_is_an_error_with_its_message(tmp_path) -> None:
    with pytest.raises(CampaignError, match="exited with 2: .*no_such.toml"):
        campaigns.time_montecarlo(tmp_path / "no_such.toml", 2, 0)


@pytest.mark.parametrize("arguments, message", [
    (["--lap-runs", "3"], "--lap-runs applies to --campaigns alone"),
    (["--campaigns", "--lap-runs", "-1"], "--lap-runs must be an integer in [0, 1,000,000]"),
    (["--campaigns", "--embedded"], "--campaigns does not apply to --embedded"),
])
def test_bad_campaign_options_are_refused_before_anything_runs(tmp_path, capsys, arguments,
                                                               message) -> None:
    out = tmp_path / "results"
    assert main(["bench", "--quick", *arguments, "--out", str(out)]) == 2
    assert message in capsys.readouterr().err
    assert not out.exists()
