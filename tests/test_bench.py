"""`rlmpc bench --quick`: the output files, their schema and the peers' agreement.

Nothing here checks a time: only that every entry was measured and that the peers which
solve the same QP gave the same first input.
"""

import json
import math

import pytest

from rlmpc.bench.plots import PLOT_FILES, plot_writers
from rlmpc.bench.runner import DESCRIPTIONS, FLOOR, OURS, PEERS, QUICK, TRAJECTORY_PEERS
from rlmpc.cli import main

ENTRY_KEYS = {
    "decision_variables", "steps", "median_s", "p99_s", "max_s", "mean_s",
    "outliers_over_10x_median", "solver_reported_median_s", "mean_qp_iterations",
    "active_set_share", "solver_failures", "description", "quantiles_s",
}


@pytest.fixture(scope="module")
def quick_bench(tmp_path_factory):
    pytest.importorskip("cvxpy")
    pytest.importorskip("do_mpc")
    out = tmp_path_factory.mktemp("bench")
    assert main(["bench", "--quick", "--out", str(out)]) == 0
    return out, json.loads((out / "bench.json").read_text())


def test_writes_both_files_the_figures_and_nothing_else(quick_bench):
    out, _ = quick_bench
    assert sorted(p.name for p in out.iterdir()) == sorted(["bench.json", "bench.md",
                                                            *PLOT_FILES])
    text = (out / "bench.md").read_text()
    assert "## Scenario `paper`" in text and "## Scenario `stress`" in text
    assert "## Scenario `figure_eight`" in text and "envelope tube design" in text
    assert "cross-machine" in text


def test_every_entry_is_measured_with_the_schema(quick_bench):
    _, content = quick_bench
    assert set(content["scenarios"]) == {"paper", "stress", "figure_eight"}
    assert set(OURS) | set(PEERS) | set(FLOOR) == set(DESCRIPTIONS)
    for name, scenario in content["scenarios"].items():
        entries = scenario["entries"]
        peers = TRAJECTORY_PEERS if name == "figure_eight" else PEERS
        assert set(entries) == set(OURS) | set(peers) | set(FLOOR)
        for name, entry in entries.items():
            assert set(entry) == ENTRY_KEYS
            expected = QUICK.peer_steps if name in PEERS else QUICK.steps
            assert entry["steps"] == expected
            assert 0 < entry["median_s"] <= entry["p99_s"] <= entry["max_s"]
            assert entry["solver_failures"] == 0
        assert entries["robust_lmpc"]["decision_variables"] == 4
        assert entries["mpc"]["decision_variables"] == 30
        ratios = scenario["ratios"]
        assert ratios["paper_over_ours"]["cross_machine"] is True
        assert math.isclose(ratios["peer_over_ours"]["cvxpy_robust_lmpc"],
                            entries["cvxpy_robust_lmpc"]["median_s"]
                            / entries["robust_lmpc"]["median_s"])
    assert content["machine"]["cores"] >= 1 and content["machine"]["processor"]
    assert content["versions"]["daqp"] and content["versions"]["cvxpy"]
    assert content["design"]["total_ms"] > 0 and content["simulation"]["steps_per_s_median"] > 0
    for target in content["targets"]:
        if target["bound"] == "reported":
            assert target["met"] is None
        else:
            assert target["met"] in (True, False)
        assert math.isfinite(target["measured"]) and target["measured"] > 0


def test_figure_eight_figures_and_targets(quick_bench):
    _, content = quick_bench
    eight = content["scenarios"]["figure_eight"]
    assert "figure-eight" in eight["description"]
    assert set(eight["ratios"]["peer_over_ours"]) == {"cvxpy_robust_lmpc"}
    design = content["design_figure_eight"]
    assert design["windows"] == 300
    for key in ("envelope_tube_ms", "window_condensing_us", "controller_ms"):
        assert math.isfinite(design[key]) and design[key] > 0
    low, high = design["envelope"]["speed"]
    assert 0 < low < high
    targets = {t["target"]: t for t in content["targets"]}
    for what, bound in (("robust LMPC figure_eight median / paper median", "<= 1.5"),
                        ("CVXPY / ours, figure_eight", ">= 1000"),
                        ("envelope tube design, figure_eight (ms)", "<= 100"),
                        ("RobustLMPC construction, figure_eight (ms)", "<= 20")):
        assert targets[what]["bound"] == bound
    assert targets["envelope tube design, figure_eight (ms)"]["measured"] == \
        design["envelope_tube_ms"]
    assert "do-mpc / ours, figure_eight" not in targets


def test_the_native_and_python_steps_and_the_exported_c_loop_are_measured(quick_bench):
    _, content = quick_bench
    for scenario in content["scenarios"].values():
        ratios = scenario["ratios"]["python_over_native"]
        assert ratios["robust_lmpc"] > 0 and ratios["lmpc"] > 0
    exported = content["exported"]
    if "missing" not in exported:  # no compiler: reported as missing, never dropped
        assert exported["steps"] == 160 * exported["repeats"] and exported["mean_step_s"] > 0
        assert exported["worst_difference"] <= 1e-9
    pair = content["exported_stress"]
    if "missing" not in pair:  # both exports replayed their Python steps' stress loops
        assert pair["steps"] == 160 and pair["repeats"] == QUICK.export_repeats
        assert pair["lmpc_worst_difference"] <= 1e-9 and pair["mpc_worst_difference"] <= 1e-9
        assert pair["mpc_over_lmpc"] == pair["mpc_median_step_s"] / pair["lmpc_median_step_s"]
    floor = content["floor_c"]
    if "missing" not in floor:  # DAQP's update + solve, and its own timer, in one C loop
        assert floor["calls"] == 160 and floor["failures"] == 0
        assert floor["update_solve_s"] > 0 and floor["inside_s"] > 0
    robust, floor = content["exported_stress_robust"], content["floor_c_stress"]
    if "missing" not in robust:  # the exported robust LMPC replayed its Python step's loop
        assert robust["steps"] == 160 and robust["worst_difference"] <= 1e-9
    if "missing" not in floor:  # DAQP alone on that loop's QPs
        assert floor["calls"] == 160 and floor["failures"] == 0
    targets = {t["target"]: t for t in content["targets"]}
    assert targets["exported C step in a C loop / DAQP update + solve in a C loop, paper"][
        "bound"] == "<= 3"
    assert targets["exported C step in a C loop / DAQP update + solve in a C loop, stress"][
        "bound"] == "<= 3"
    assert targets["exported C step in a C loop / DAQP's own timer (no LDP update), paper"][
        "bound"] == "reported"
    assert targets["LMPC speed-up over standard MPC (exported C step in a C loop), stress"][
        "bound"] == ">= 3"


def test_peers_solving_the_same_qp_agree_with_ours(quick_bench):
    _, content = quick_bench
    for name, scenario in content["scenarios"].items():
        agreement = scenario["first_input_agreement"]
        if name == "figure_eight":  # the same time-varying windows, solved by CVXPY
            assert set(agreement) == {"cvxpy_robust_lmpc"}
            assert agreement["cvxpy_robust_lmpc"]["max_abs_difference"] <= 1e-6
            continue
        for peer in ("cvxpy_robust_lmpc", "qpsolvers_quadprog_robust_lmpc"):
            assert agreement[peer]["same_problem"]
            assert agreement[peer]["max_abs_difference"] <= 1e-6
        assert agreement["do_mpc_nmpc"]["same_problem"] is False


def test_stress_scenario_activates_constraints(quick_bench):
    _, content = quick_bench
    stress = content["scenarios"]["stress"]["entries"]
    assert stress["robust_lmpc"]["active_set_share"] > 0.1
    assert stress["daqp_call"]["active_set_share"] == pytest.approx(
        stress["robust_lmpc"]["active_set_share"])


def test_bad_steps_are_refused(tmp_path, capsys):
    assert main(["bench", "--quick", "--steps", "0", "--out", str(tmp_path / "b")]) == 2
    assert "steps must be an integer >= 1, got 0" in capsys.readouterr().err
    assert not (tmp_path / "b").exists()


def test_the_figures_are_pngs_with_content_and_drawn_again_from_bench_json(quick_bench,
                                                                           tmp_path):
    from PIL import Image

    out, content = quick_bench
    for name in PLOT_FILES:
        path = out / name
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", name
        with Image.open(path) as image:
            width, height = image.size
            assert width >= 600 and height >= 400, name
            colours = image.convert("RGB").getcolors(maxcolors=100_000)
            assert colours is None or len(colours) > 50, name  # not a blank canvas
    for entry in content["scenarios"]["paper"]["entries"].values():
        quantiles = entry["quantiles_s"]
        assert len(quantiles) == 101 and quantiles == sorted(quantiles)
        assert quantiles[50] == pytest.approx(entry["median_s"])
        assert quantiles[100] == pytest.approx(entry["max_s"])
    for name, draw in plot_writers(content).items():  # bench.json alone draws them again
        draw(tmp_path / name)
        assert (tmp_path / name).stat().st_size > 10_000, name


@pytest.mark.parametrize("kind", ["file", "inside_a_file", "png_is_a_folder"])
def test_a_bad_out_is_refused_before_anything_is_measured(tmp_path, capsys, monkeypatch, kind):
    from rlmpc.bench import runner

    def never(*args, **kwargs):
        raise AssertionError("measured before --out was checked")

    monkeypatch.setattr(runner, "run_benchmark", never)
    if kind == "file":
        out = tmp_path / "out"
        out.write_text("a file")
    elif kind == "inside_a_file":
        (tmp_path / "file").write_text("a file")
        out = tmp_path / "file" / "out"
    else:
        out = tmp_path / "out"
        (out / "bench_ratios.png").mkdir(parents=True)
    before = sorted(p.name for p in tmp_path.rglob("*"))
    assert main(["bench", "--quick", "--no-peers", "--out", str(out)]) == 2
    assert "rlmpc: error:" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.rglob("*")) == before  # nothing written
