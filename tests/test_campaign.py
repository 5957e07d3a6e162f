"""Monte Carlo campaigns: the same rows on every executor, resume, and the linear guarantee."""

from __future__ import annotations

import json
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import rlmpc
from rlmpc.cli import main
from rlmpc.errors import CampaignError, DependencyError, ParameterError
from rlmpc.studies import build
from rlmpc.studies.campaign import run_campaign, run_chunk
from rlmpc.studies.campaign_rows import TIMING_COLUMNS
from rlmpc.studies.campaign_spec import CampaignSpec, run_seed
from rlmpc.studies.scenario import paper_scenario

PAPER = paper_scenario()


def _store(out: Path) -> pd.DataFrame:
    return pd.read_parquet(out / "runs.parquet").drop(columns=list(TIMING_COLUMNS))


@pytest.mark.parametrize(("plant", "spread"), [("linear", 0.01), ("nonlinear", 0.03)])
def test_rows_equal_the_experiment_with_the_run_seed(plant: str, spread: float) -> None:
    """A campaign row is what run_experiment reports for that run's seed."""
    scenario = replace(PAPER, plant=plant, slip_spread=spread, steps=40)
    spec = CampaignSpec(scenario, runs=3, controllers=("robust_lmpc", "lmpc"), seed=7)
    rows = run_chunk(spec.chunks()[0])["rows"]
    for run in range(3):
        config = replace(build.experiment_config(scenario), seed=run_seed(7, run))
        experiment = rlmpc.run_experiment(config, build.problem(scenario))
        for name in ("robust_lmpc", "lmpc"):
            row = next(r for r in rows if r["run"] == run and r["controller"] == name)
            result = experiment.results[name]
            assert row["seed"] == config.seed
            assert row["violations"] == result.violations
            assert row["tube_exits"] == result.tube_exits
            assert row["max_tube_gauge"] == pytest.approx(result.max_tube_gauge, rel=1e-12)
            assert row["qp_failures"] == result.qp_failures
            assert row["fallbacks"] == result.fallbacks
            assert row["samples"] == 41
            final = [row[f"final_{c}"] for c in ("ex_m", "ey_m", "etheta_rad")]
            assert final == result.error[-1].tolist()  # bit for bit the same trajectory
            rms = np.sqrt(np.mean(result.error**2, axis=0))
            assert [row[f"rms_{c}"] for c in ("ex_m", "ey_m", "etheta_rad")] == rms.tolist()
    if plant == "nonlinear":  # the full gauge path (exits counted sample by sample) ran
        assert any(r["tube_exits"] > 0 for r in rows)


def test_rows_do_not_depend_on_chunks_or_workers(tmp_path: Path) -> None:
    scenario = replace(PAPER, steps=30, initial_error_low=(-0.1, -0.1, -0.1),
                       initial_error_high=(0.1, 0.1, 0.1))
    a = run_campaign(CampaignSpec(scenario, runs=9, chunk_size=9), tmp_path / "a", workers=1,
                     progress=False)
    b = run_campaign(CampaignSpec(scenario, runs=9, chunk_size=2), tmp_path / "b", workers=2,
                     progress=False)
    assert a.complete and b.complete and b.chunks == 5
    pd.testing.assert_frame_equal(_store(tmp_path / "a"), _store(tmp_path / "b"))
    store = _store(tmp_path / "a")
    assert len(set(store["e0_ex_m"])) == 9  # a drawn initial error per run
    assert (store["e0_ex_m"].abs() <= 0.1).all()


def test_dask_local_cluster_matches_the_local_executor(tmp_path: Path) -> None:
    distributed = pytest.importorskip("distributed")
    scenario = replace(PAPER, steps=60, grid=(("pole", (0.8, 0.9)),))
    spec = CampaignSpec(scenario, runs=10, chunk_size=4)  # 2 points x 10 = 20 runs
    local = run_campaign(spec, tmp_path / "local", workers=2, progress=False)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  host="127.0.0.1", dashboard_address=None) as cluster:
        remote = run_campaign(spec, tmp_path / "dask", scheduler=cluster.scheduler_address,
                              progress=False)
    assert local.complete and remote.complete
    frame = _store(tmp_path / "local")
    assert len(frame) == 40 and sorted(set(frame["pole"])) == [0.8, 0.9]
    pd.testing.assert_frame_equal(frame, _store(tmp_path / "dask"))


def test_resume_gives_the_uninterrupted_store(tmp_path: Path) -> None:
    spec = CampaignSpec(replace(PAPER, steps=30), runs=12, chunk_size=3, trace=(4,))
    whole = run_campaign(spec, tmp_path / "whole", workers=1, progress=False)
    first = run_campaign(spec, tmp_path / "cut", workers=1, progress=False, max_chunks=2)
    assert not first.complete and first.chunks_done == 2
    assert not (tmp_path / "cut" / "runs.parquet").exists()
    parts = sorted((tmp_path / "cut" / "parts").iterdir())
    stamps = [p.stat().st_mtime_ns for p in parts]
    (tmp_path / "cut" / "parts" / ".chunk_00002.parquet.123.tmp").write_bytes(b"half")
    second = run_campaign(spec, tmp_path / "cut", workers=2, progress=False)
    assert second.complete and second.chunks_run == 2  # only the missing chunks
    assert [p.stat().st_mtime_ns for p in parts] == stamps
    pd.testing.assert_frame_equal(_store(tmp_path / "whole"), _store(tmp_path / "cut"))
    assert not list((tmp_path / "cut").rglob("*.tmp"))
    trace = pd.read_parquet(tmp_path / "cut" / "traces" / "run_00004.parquet")
    assert len(trace) == 2 * 31 and set(trace["controller"]) == {"robust_lmpc", "lmpc"}
    assert trace["tube_gauge"][trace["controller"] == "robust_lmpc"].max() <= 1.0
    again = run_campaign(spec, tmp_path / "cut", workers=1, progress=False)
    assert again.complete and again.chunks_run == 0
    assert whole.complete and whole.chunks == 4


def test_another_campaign_in_the_same_folder_is_refused(tmp_path: Path) -> None:
    scenario = replace(PAPER, steps=10)
    run_campaign(CampaignSpec(scenario, runs=2), tmp_path, workers=1, progress=False)
    with pytest.raises(CampaignError, match="differs in runs"):
        run_campaign(CampaignSpec(scenario, runs=3), tmp_path, workers=1, progress=False)
    with pytest.raises(CampaignError, match="differs in scenario"):
        run_campaign(CampaignSpec(replace(scenario, pole=0.8), runs=2), tmp_path, workers=1,
                     progress=False)


def test_summary_and_figures(tmp_path: Path) -> None:
    scenario = replace(PAPER, plant="nonlinear", slip_spread=0.03, steps=40)
    result = run_campaign(CampaignSpec(scenario, runs=6, controllers=("robust_lmpc", "mpc")),
                          tmp_path, workers=1, progress=False)
    names = {p.name for p in result.written}
    assert names == {"runs.parquet", "summary.json", "envelope.png", "final_errors.png"}
    for name in ("envelope.png", "final_errors.png"):
        assert (tmp_path / name).read_bytes().startswith(b"\x89PNG")
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["campaign"]["rows"] == 12
    robust = summary["controllers"]["robust_lmpc"]
    stats = robust["metrics"]["max_tube_gauge"]
    assert list(stats) == ["max", "p99", "p95", "median"]
    assert stats["max"] >= stats["p99"] >= stats["p95"] >= stats["median"]
    store = pd.read_parquet(tmp_path / "runs.parquet")
    mine = store[store["controller"] == "robust_lmpc"]
    assert robust["totals"]["tube_exits"] == mine["tube_exits"].sum() > 0
    assert robust["totals"]["share_of_samples_outside_tube"] == pytest.approx(
        mine["tube_exits"].sum() / (6 * 41))
    assert stats["max"] == mine["max_tube_gauge"].max()


@pytest.mark.parametrize("kind", ["uniform", "vertex"])
def test_robust_lmpc_never_leaves_the_tube_on_the_linear_model(tmp_path: Path, kind: str) -> None:
    """The guarantee over 500 runs each with d uniform in D and at its vertices."""
    scenario = replace(PAPER, disturbance=kind)
    run_campaign(CampaignSpec(scenario, runs=500, controllers=("robust_lmpc",), seed=11),
                 tmp_path, workers=2, progress=False)
    store = pd.read_parquet(tmp_path / "runs.parquet")
    assert len(store) == 500 and store["samples"].min() == 161
    assert store["tube_exits"].sum() == 0
    assert store["max_tube_gauge"].max() <= 1.0
    assert store["violations"].sum() == 0
    assert store["qp_failures"].sum() == 0
    assert store["fallbacks"].sum() == 0


def test_bad_specs() -> None:
    with pytest.raises(ParameterError, match="unknown controller 'pid'"):
        CampaignSpec(PAPER, runs=2, controllers=("pid",))
    with pytest.raises(ParameterError, match="runs must be an integer >= 1, got 0"):
        CampaignSpec(PAPER, runs=0)
    with pytest.raises(ParameterError, match="trace run 5 is not a run index"):
        CampaignSpec(PAPER, runs=5, trace=(5,))


def test_missing_extras_name_the_extra(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    spec = CampaignSpec(replace(PAPER, steps=5), runs=1)
    monkeypatch.setitem(sys.modules, "distributed", None)
    with pytest.raises(DependencyError, match=r"pip install 'rlmpc\[dask\]'"):
        run_campaign(spec, tmp_path / "d", scheduler="tcp://127.0.0.1:8786", progress=False)
    monkeypatch.setitem(sys.modules, "pyarrow", None)
    with pytest.raises(DependencyError, match=r"pip install 'rlmpc\[campaign\]'"):
        run_campaign(spec, tmp_path / "p", progress=False)


def test_montecarlo_command(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "s.toml"
    path.write_text("[run]\nsteps = 20\n[campaign]\nseed = 3\n[campaign.grid]\n"
                    "slip_spread = [0.01, 0.02]\n[disturbance]\nset = \"slip\"\n")
    out = tmp_path / "mc"
    code = main(["montecarlo", str(path), "--runs", "3", "--out", str(out), "--workers", "1",
                 "--controllers", "tube_mpc,lmpc", "--trace", "1"])
    captured = capsys.readouterr()
    assert code == 0, captured.err
    assert "Tube MPC" in captured.out and "LMPC" in captured.out
    store = pd.read_parquet(out / "runs.parquet")
    assert len(store) == 2 * 3 * 2 and set(store["slip_spread"]) == {0.01, 0.02}
    assert sorted(p.name for p in (out / "traces").iterdir()) == [
        "run_00001_point_000.parquet", "run_00001_point_001.parquet"]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["campaign"]["seed"] == 3 and len(summary["points"]) == 2
    halfwidths = [t["halfwidths"] for t in summary["tube"]]
    assert halfwidths[0] != halfwidths[1]  # D, hence Z, from each slip spread


@pytest.mark.parametrize(("args", "message"), [
    (["--controllers", "pid"], "unknown controller 'pid'"),
    (["--trace", "a,b"], "--trace must be comma-separated run indices"),
    (["--workers", "0"], "workers must be an integer >= 1, got 0"),
])
def test_montecarlo_bad_options_are_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                             args: list[str], message: str) -> None:
    code = main(["montecarlo", "--runs", "2", "--out", str(tmp_path / "mc"), *args])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    assert len(err) == 1 and err[0].startswith("rlmpc: error: ") and message in err[0]


def test_a_scenario_without_a_tube_writes_nothing(tmp_path: Path) -> None:
    scenario = replace(PAPER, disturbance_box=(0.5, 0.0, 0.5))  # Z wider than E
    with pytest.raises(rlmpc.EmptyTightenedSetError):
        run_campaign(CampaignSpec(scenario, runs=2), tmp_path / "mc", progress=False)
    assert not (tmp_path / "mc").exists()
