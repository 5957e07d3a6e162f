"""The certified funnel law online (rlmpc.control.funnel_law, funnel.c, [tube] model =
"funnel"): the controller executes the certificate's law, its Python and C steps agree to
1e-12, and on the exact slipping robot under the three adversaries of
rlmpc.studies.slip_attack it never leaves the certificate's sets, E or the wheel limits."""

from __future__ import annotations

import dataclasses
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from rlmpc.control.funnel_law import CertifiedLMPC, FunnelLaw
from rlmpc.control.native import NATIVE_STEP, NativeController, controller_spec
from rlmpc.control.step import PlanSource
from rlmpc.errors import ParameterError, ShapeError
from rlmpc.studies import build
from rlmpc.studies.experiment import run_experiment
from rlmpc.studies.funnel_run import certified_controller
from rlmpc.studies.report import summary
from rlmpc.studies.scenario import load_scenario
from rlmpc.studies.slip_attack import (
    ADVERSARIES,
    SETTLED_UNDER_SLIP,
    attack,
    convergence,
    settling_time,
)
from rlmpc.studies.slip_certificate import CircleCertificate

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
native = pytest.mark.skipif(not NATIVE_STEP, reason="the C step was not built")


@pytest.fixture(scope="module")
def paper_run():  # type: ignore[no-untyped-def]
    """rlmpc run's experiment on examples/certified_paper.toml (slip +-0.02, the paper's e(0))."""
    scenario = load_scenario(EXAMPLES / "certified_paper.toml")
    config = build.experiment_config(scenario)
    assert config.tube_model == "funnel"
    problem = build.problem(scenario)
    return problem, run_experiment(config, problem)


def test_the_run_certifies_and_records_the_certificate(paper_run) -> None:  # type: ignore[no-untyped-def]
    _, experiment = paper_run
    certificate = experiment.funnel
    assert isinstance(certificate, CircleCertificate)
    assert certificate.slip_spread == 0.02 and certificate.handoff > 0
    np.testing.assert_array_equal(certificate.initial_error, [-0.10, -0.20, -0.20])
    tube = summary(experiment)["tube"]
    assert tube["certified_on"] == "nonlinear" and tube["certified_controller"] == "certified"
    proof = tube["certificate"]
    assert proof["handoff_sample"] == certificate.handoff
    assert proof["error_margin"] > 0.0 and proof["wheel_margin"] > 0.0
    assert "for ever" in proof["proved"]
    row = summary(experiment)["controllers"]["certified"]
    assert row["tube_exits"] == 0 and row["violations"] == 0
    assert row["qp_failures"] == 0 and row["fallbacks"] == 0 and row["saturated_samples"] == 0
    assert row["max_tube_gauge"] <= 1.0 + 1e-9


def test_the_certified_run_settles_within_1_5_times_the_linear_tube(paper_run) -> None:  # type: ignore[no-untyped-def]
    """The convergence claim on the run's own slip sequence (the same for every controller)."""
    problem, experiment = paper_run
    ts = problem.model.ts
    certified = settling_time(experiment.results["certified"].error[1:], ts, SETTLED_UNDER_SLIP)
    linear = settling_time(experiment.results["robust_lmpc"].error[1:], ts, SETTLED_UNDER_SLIP)
    assert np.isfinite(linear) and certified <= 1.5 * linear, (certified, linear)


def test_the_certified_law_settles_within_1_5_times_the_linear_tube_under_bang_bang(
        paper_run) -> None:  # type: ignore[no-untyped-def]
    """rlmpc.studies.slip_attack.convergence: nominal slip, and the same bang-bang sequences
    of +-0.02 for both controllers (3 of them here)."""
    _, experiment = paper_run
    times = convergence(experiment.funnel, seeds=3)
    for key in ("nominal_slip", "bang_bang_median", "bang_bang_worst"):
        linear = times["linear_tube"][key]
        assert np.isfinite(linear) and times["certified"][key] <= 1.5 * linear, (key, times)


def test_the_controller_applies_the_certificates_law(paper_run) -> None:  # type: ignore[no-untyped-def]
    """u(k) = u_bar(k) + K (e - e_bar(k)) before the handoff and K e after it, as the
    certificate's own command; e_bar+ is the next row of the nominal (0 from k*)."""
    problem, experiment = paper_run
    certificate = experiment.funnel
    controller = certified_controller(problem, certificate, native=False)
    rng = np.random.default_rng(3)
    e = certificate.initial_error.copy()
    controller.reset(e)
    for k in range(certificate.handoff + 5):
        step = controller.step(e)
        np.testing.assert_allclose(step.feedback, certificate.command(k, e), rtol=0, atol=1e-12)
        assert step.source is PlanSource.CERTIFIED and step.iterations == 0
        expected = certificate.nominal[k + 1] if k + 1 < certificate.handoff else np.zeros(3)
        np.testing.assert_array_equal(controller.nominal, expected)
        e = e + rng.normal(0.0, 0.01, 3)


@native
@pytest.mark.parametrize("start", [0, 3, 40])
def test_python_and_c_steps_agree(paper_run, start: int) -> None:  # type: ignore[no-untyped-def]
    problem, experiment = paper_run
    twins = [certified_controller(problem, experiment.funnel, native=flag)
             for flag in (False, True)]
    assert twins[1].native and not twins[0].native
    rng = np.random.default_rng(start)
    e = np.array([-0.1, -0.2, -0.2]) + rng.normal(0.0, 0.02, 3)
    for twin in twins:
        twin.reset(e, start=start)
    np.testing.assert_array_equal(twins[0].nominal, twins[1].nominal)
    for _ in range(30):
        python, c = (twin.step(e) for twin in twins)
        for a, b in zip(python[:3], c[:3], strict=True):
            np.testing.assert_allclose(a, b, rtol=0, atol=1e-12)
        assert python[3:] == c[3:] or (python.status, python.source, python.saturated) == (
            c.status, c.source, c.saturated)
        np.testing.assert_allclose(twins[0].nominal, twins[1].nominal, rtol=0, atol=1e-12)
        e = e + rng.normal(0.0, 0.05, 3)  # far outside the funnel too: the law is the same


@pytest.mark.parametrize("adversary", ADVERSARIES)
def test_no_adversary_moves_the_online_controller_out_of_the_certificate(paper_run,
                                                                         adversary: str) -> None:  # type: ignore[no-untyped-def]
    """From the paper's e(0), slip chosen per sample against the certificate's next set."""
    problem, experiment = paper_run
    controller = certified_controller(problem, experiment.funnel)
    counts = attack(problem, experiment.funnel, adversary, 2, 160, seed=11,
                    controller=controller)
    assert counts.steps == 320
    assert (counts.exits, counts.violations, counts.failures, counts.saturated) == (0, 0, 0, 0)
    assert counts.max_gauge <= 1.0 + 1e-9


def test_the_design_refuses_a_funnel_out_of_place(paper_run) -> None:  # type: ignore[no-untyped-def]
    problem, experiment = paper_run
    design = certified_controller(problem, experiment.funnel, native=False).design
    assert design.funnel == 1 and design.funnel_handoff == experiment.funnel.handoff
    for change in ({"funnel": 2}, {"funnel": 0}):  # (robust = 0 fails its maps' lengths first)
        with pytest.raises(ParameterError, match="funnel") as info:
            dataclasses.replace(design, **change)
        assert "\n" not in str(info.value)
    with pytest.raises(ShapeError, match="funnel_nominal"):
        dataclasses.replace(design, funnel_handoff=design.funnel_handoff + 1)


@native
def test_the_native_binding_refuses_a_funnel_out_of_place(paper_run) -> None:  # type: ignore[no-untyped-def]
    problem, experiment = paper_run
    controller = certified_controller(problem, experiment.funnel, native=False)
    spec = controller_spec(controller, 1e-9)
    for change in ({"funnel": 2}, {"robust": 0, "funnel": 1}, {"funnel": 0}):
        with pytest.raises(ValueError, match="funnel"):
            NativeController({**spec, **change})
    with pytest.raises(ValueError):
        NativeController({**spec, "funnel_handoff": spec["funnel_handoff"] + 1})


def test_a_law_of_the_wrong_shape_is_refused() -> None:
    with pytest.raises(ShapeError, match="2 x 3"):
        FunnelLaw(np.zeros((3, 3)), np.zeros((0, 3)), np.zeros((0, 2)))
    with pytest.raises(ShapeError, match="one of each"):
        FunnelLaw(np.zeros((2, 3)), np.zeros((2, 3)), np.zeros((1, 2)))
    with pytest.raises(ParameterError, match="finite"):
        FunnelLaw(np.full((2, 3), np.nan), np.zeros((0, 3)), np.zeros((0, 2)))
    with pytest.raises(ParameterError, match="FunnelLaw"):
        CertifiedLMPC(build.problem(load_scenario(EXAMPLES / "certified_paper.toml")),
                      "law")  # type: ignore[arg-type]


@pytest.mark.parametrize("text", [
    '[tube]\nstart_box = [0.01, 0.01, 0.01]\n',  # the linear tube reads none
    '[tube]\nmodel = "nonlinear"\nstart_box = [0.0, 0.0, 0.0]\n',
    '[tube]\nmodel = "funnel"\nstart_box = [-0.01, 0.0, 0.0]\n',
    '[tube]\nmodel = "funnel"\nstart_box = [0.01, nan, 0.0]\n',
    '[tube]\nmodel = "funnel"\nstart_box = [0.01, 0.0]\n',
    '[tube]\nmodel = "funnel"\nstart_box = [1e9, 0.0, 0.0]\n',
    '[tube]\nmodel = "funnel"\n[estimation]\nslip = true\n',
])
def test_hostile_funnel_keys_are_refused_in_one_line(tmp_path: Path, text: str) -> None:
    path = tmp_path / "s.toml"
    path.write_text(text)
    with pytest.raises((ParameterError, ValueError)) as info:
        build.experiment_config(load_scenario(path))
    assert "\n" not in str(info.value).strip()
    assert "start_box" in str(info.value) or "slip" in str(info.value)


def test_a_planning_controller_has_no_funnel() -> None:
    from rlmpc.control.controller import LMPC
    from rlmpc.control.robust import RobustLMPC
    from rlmpc.model.problem import paper_problem

    for controller in (LMPC(paper_problem(), native=False),
                       RobustLMPC(paper_problem(), native=False)):
        design = controller.design
        assert (design.funnel, design.funnel_handoff) == (0, 0)
        assert design.funnel_gain is None and design.funnel_nominal is None


def test_the_export_refuses_the_certified_law_without_a_funnel_scenario() -> None:
    from rlmpc.export.design import scenario_controller

    with pytest.raises(ParameterError, match="funnel") as info:
        scenario_controller(load_scenario(EXAMPLES / "nonlinear_slip.toml"), "certified")
    assert "\n" not in str(info.value)


@pytest.mark.skipif(shutil.which("make") is None or shutil.which("cc") is None,
                    reason="make and a C compiler are needed")
def test_the_exported_law_replays_the_python_step(paper_run, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    """The exported C (make check) against the Python step's closed loop, off the model
    too (the export's test vectors), to the export's own bound."""
    from rlmpc.export.codegen import export_controller

    problem, experiment = paper_run
    controller = certified_controller(problem, experiment.funnel, native=False)
    summary_ = export_controller(controller, tmp_path / "out",
                                 e0=experiment.funnel.initial_error.copy(), test_steps=60)
    assert summary_["controller"].startswith("certified funnel law")
    done = subprocess.run(["make", "-s", "-C", str(tmp_path / "out"), "check"],
                          capture_output=True, text=True, timeout=300, check=False)
    assert done.returncode == 0, done.stderr[-2000:]
    assert "status_differs 0 source_differs 0" in done.stdout, done.stdout


def test_certify_checks_the_frontier_files_before_any_work(tmp_path: Path) -> None:
    """--frontier writes frontier.json and frontier.png: a folder where one cannot be
    written is refused before the first certificate (this returns at once)."""
    from rlmpc.errors import OutputPathError
    from rlmpc.studies.certify_command import certify_scenario

    (tmp_path / "frontier.png").mkdir()  # a folder where the figure would go
    with pytest.raises(OutputPathError, match="frontier.png"):
        certify_scenario(load_scenario(EXAMPLES / "certified_paper.toml"), tmp_path,
                         frontier=True)
    assert not (tmp_path / "certificate.json").exists()


def test_the_frontier_figure_shows_certified_and_refused(tmp_path: Path) -> None:
    from PIL import Image

    from rlmpc.studies.frontier_plot import draw_frontier

    rows = [{"scale": 0.0, "start_halfwidths": [0.0, 0.0, 0.0], "largest_certified": 0.021,
             "smallest_refused": 0.022},
            {"scale": 1.0, "start_halfwidths": [0.01, 0.01, 0.02], "largest_certified": None,
             "smallest_refused": 0.001}]
    draw_frontier(rows, "t", tmp_path / "f")  # a name without suffix: still a PNG
    with Image.open(tmp_path / "f") as image:
        assert image.format == "PNG" and image.size[0] > 100
