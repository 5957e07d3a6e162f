"""The designed controller as one typed value and its one field table.

The committed ``rlmpc_fields.h`` is what the table generates; the value is built by the
classes that own the data and checked against the table; the export writes it with
designated initialisers only; control/ has no import circle, type-only imports included.
"""

from __future__ import annotations

import ast
import dataclasses
import re
from pathlib import Path

import numpy as np
import pytest

from rlmpc import LMPC, RobustLMPC, paper_problem
from rlmpc.control.design import (
    DESIGN_CLASSES,
    ControllerDesign,
    QPDesign,
    as_mapping,
    scaled_tolerances,
)
from rlmpc.control.design_header import HEADER_PATH, fields_header
from rlmpc.control.layout import c_expression, layout
from rlmpc.control.native import NATIVE_STEP, NativeController
from rlmpc.control.qp import QPStatus
from rlmpc.control.step import PlanSource, StepCode
from rlmpc.errors import ParameterError, ShapeError
from rlmpc.export.codegen import _DataWriter
from rlmpc.model.paths import figure_eight_trajectory

PAPER = paper_problem()
CONTROL = Path(__file__).resolve().parent.parent / "src" / "rlmpc" / "control"


def test_the_committed_header_is_what_the_field_table_generates() -> None:
    assert HEADER_PATH.read_text(encoding="ascii") == fields_header(), (
        "rlmpc_fields.h is stale: run python -m rlmpc.control.design_header")


def test_the_header_carries_every_field_and_code_of_the_python_side() -> None:
    header = fields_header()
    for cls in DESIGN_CLASSES:
        macro = re.search(rf"#define RLMPC_{cls.C_NAME[6:].upper()}_FIELDS\(.*?\n\n", header,
                          re.S)
        assert macro is not None, cls.__name__
        names = re.findall(r"^    [A-Z]+\((\w+)", macro.group(0), re.M)
        assert names == [f.name for f in dataclasses.fields(cls)], cls.__name__
    for members in (QPStatus, StepCode):
        for member in members:
            assert re.search(rf"RLMPC_{member.name} = {int(member)}\b", header), member
    assert "RLMPC_FROM_PLAN = 0" in header and f"RLMPC_RELAXED = {int(PlanSource.RELAXED)}" \
        in header


def test_lengths_translate_to_c_through_pointers_and_embedded_structs() -> None:
    kinds = {cls.__name__: {f.name: f for f in layout(cls)} for cls in DESIGN_CLASSES}
    assert c_expression("(planner.qp.size + 2 * n * robust) * outputs", kinds,
                        "ControllerDesign") == (
        "((RLMPC_COUNT(d->planner.qp->size) + ((2 * RLMPC_STATES) * RLMPC_COUNT(d->robust)))"
        " * RLMPC_COUNT(d->outputs))")
    assert c_expression("source is None", kinds, "QPDesign") == "(d->source == NULL)"
    with pytest.raises(ValueError, match="uses"):
        c_expression("size / 2", kinds, "QPDesign")


def _controllers() -> list[LMPC | RobustLMPC]:
    eight = dataclasses.replace(PAPER, model=dataclasses.replace(
        PAPER.model, reference=figure_eight_trajectory(6.0, 60.0, PAPER.model.ts)))
    return [LMPC(PAPER, native=False), RobustLMPC(PAPER, native=False),
            RobustLMPC(PAPER, native=False, recovery=False), LMPC(eight, native=False),
            RobustLMPC(eight, native=False)]


@pytest.fixture(scope="module")
def controllers() -> list[LMPC | RobustLMPC]:
    return _controllers()


def test_each_controller_builds_its_design_once_from_its_parts(controllers) -> None:  # type: ignore[no-untyped-def]
    for controller in controllers:
        design = controller.design
        assert design is controller.design  # built once
        assert isinstance(design, ControllerDesign)
        assert design.robust == int(controller.robust)
        assert design.planner.qp.size == controller.basis.size
        assert design.time_varying == int(controller.problem.model.time_varying)
        for array in _arrays(design):
            assert array.dtype == np.float64 and array.ndim == 1
            assert not array.flags.writeable  # a frozen value
        if design.time_varying:
            assert design.planner.qp.source is not None and design.planner.qp.hessian is None
            # per sample only the reference: [v_r, omega_r, w_ff] for W + Np - 1 samples
            assert design.model is not None
            assert design.samples == design.windows + controller.basis.horizon - 1
            assert design.reference.size == 4 * design.samples
            assert (design.input_map_t is None) == bool(design.robust == 1)
            assert design.planner.emergency_box is not None
            assert design.planner.emergency_lower is None
        else:
            np.testing.assert_array_equal(design.planner.qp.hessian,
                                          controller.qp.hessian.reshape(-1))
    recovering, plain = controllers[1].design, controllers[2].design
    assert recovering.outside is not None and recovering.gauge_count > 0
    assert plain.outside is None and plain.gauge_count == 0 and plain.gauge is None


def _arrays(value):  # type: ignore[no-untyped-def]
    for f in layout(type(value)):
        got = getattr(value, f.name)
        if f.kind == "array" and got is not None:
            yield got
        elif f.kind in ("pointer", "embedded") and got is not None:
            yield from _arrays(got)


def test_a_value_that_breaks_the_table_is_refused_naming_the_field(controllers) -> None:  # type: ignore[no-untyped-def]
    qp = controllers[0].design.planner.qp
    with pytest.raises(ShapeError, match=r"QPDesign\.hessian .*windows \* size \* size"):
        dataclasses.replace(qp, hessian=qp.hessian[:-1])
    with pytest.raises(ParameterError, match=r"QPDesign\.slack .* is required"):
        dataclasses.replace(qp, slack=None)
    with pytest.raises(ParameterError, match=r"QPDesign\.rows .* whole number >= 0"):
        dataclasses.replace(qp, rows=-1)
    with pytest.raises(ParameterError, match=r"QPDesign\.primal_tol .* finite"):
        dataclasses.replace(qp, primal_tol=float("nan"))
    design = controllers[0].design
    with pytest.raises(ParameterError, match=r"ControllerDesign\.ref_map .* must be None"):
        dataclasses.replace(design, ref_map=np.zeros(10))
    with pytest.raises(ShapeError, match=r"ControllerDesign\.reference .*samples \* "
                       "reference_width"):
        dataclasses.replace(design, reference=np.zeros(3))
    with pytest.raises(ParameterError, match=r"FollowerDesign\.qp .* required"):
        dataclasses.replace(design.planner, qp=None)


def test_float_tolerances_scale_the_slack_with_the_primal_tolerance(controllers) -> None:  # type: ignore[no-untyped-def]
    design = controllers[1].design
    scaled = scaled_tolerances(design, 1e-5, 3e-4)
    assert scaled.guard_tolerance == 3e-4
    for before, after in zip(design.qps(), scaled.qps(), strict=True):
        if before is None:
            assert after is None
            continue
        assert isinstance(after, QPDesign) and after.primal_tol == 1e-5
        np.testing.assert_allclose(after.slack, before.slack * 1e-5 / before.primal_tol)


@pytest.mark.skipif(not NATIVE_STEP, reason="the C step was not built")
def test_the_c_step_reads_the_value_and_its_dict_alike(controllers) -> None:  # type: ignore[no-untyped-def]
    e0 = np.array([-0.10, -0.20, -0.20])
    for controller in controllers:
        steps = []
        for given in (controller.design, as_mapping(controller.design)):
            native = NativeController(given)
            assert native.reset(e0, None, 0) == 0
            out = np.empty(controller.design.outputs)
            record = native.step(e0, out)
            steps.append((record, out.copy()))
        # (code, status, source, iterations, solve time, ...): all but the clock agree
        assert steps[0][0][:4] + steps[0][0][5:] == steps[1][0][:4] + steps[1][0][5:]
        np.testing.assert_array_equal(steps[0][1], steps[1][1])


def test_the_export_writes_designated_initialisers_only(controllers, tmp_path) -> None:  # type: ignore[no-untyped-def]
    for controller in controllers[:2] + controllers[4:]:
        source = tmp_path / "c.c"
        with open(source, "w", encoding="ascii") as out:
            writer = _DataWriter(out)
            body = writer.fields("", controller.design)
        initialisers = writer.structs + [f"static const rlmpc_controller_data c = {{\n    {body}\n}};\n"]
        for text in initialisers:
            entries = [line.strip() for line in text.splitlines()[1:-1]]
            for entry in entries:
                assert entry.startswith(".") or entry == "}," or entry == "}", entry
        given = re.findall(r"^\s*\.(\w+) = (?!NULL)", "".join(initialisers), re.M)
        assert ("ref_map" in given) == bool(controller.robust), given


def _imports(path: Path) -> set[str]:
    """The control/ modules ``path`` imports, type-only imports included."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.ImportFrom) and node.level == 1:
            if node.module:
                found.add(node.module.split(".")[0])
            else:
                found |= {alias.name for alias in node.names}
    return found


def test_control_has_no_import_circle_type_only_imports_included() -> None:
    graph = {path.stem: _imports(path) & {p.stem for p in CONTROL.glob("*.py")}
             for path in CONTROL.glob("*.py")}
    state: dict[str, int] = {}  # 1: on the path, 2: done

    def visit(module: str, path: list[str]) -> None:
        state[module] = 1
        for other in sorted(graph[module]):
            assert state.get(other) != 1, " -> ".join(path + [module, other])
            if other not in state:
                visit(other, path + [module])
        state[module] = 2

    for module in sorted(graph):
        if module not in state:
            visit(module, [])


def test_a_design_without_its_planner_is_refused_on_both_sides(controllers) -> None:  # type: ignore[no-untyped-def]
    """The planner is embedded (None would be C's zero struct) but required: the value refuses
    None, and the C parser refuses a dict without it instead of reading planner.qp (NULL)."""
    design = controllers[0].design
    with pytest.raises(ParameterError, match=r"ControllerDesign\.planner .* required"):
        dataclasses.replace(design, planner=None)
    if NATIVE_STEP:
        mapping = as_mapping(design)
        mapping["planner"] = None
        with pytest.raises(ValueError, match="lacks 'planner'"):
            NativeController(mapping)


@pytest.mark.skipif(not NATIVE_STEP, reason="the C step was not built")
@pytest.mark.parametrize("bad", [float("nan"), float("inf"), -float("inf")])
def test_the_c_parser_refuses_a_real_that_is_not_finite(controllers, bad) -> None:  # type: ignore[no-untyped-def]
    """A dict handed to the C step is checked as the value is: a NaN guard tolerance or wheel
    bound would make every command saturated or none."""
    for key in ("guard_tolerance", "wheel_upper"):
        mapping = as_mapping(controllers[1].design)
        mapping[key] = bad
        with pytest.raises(ValueError, match=f"'{key}' must be a finite real"):
            NativeController(mapping)
