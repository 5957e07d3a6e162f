"""The native binding under AddressSanitizer: its C entry points fuzzed, no memory error.

The extension's sources (``stepmodule.c``, ``step_record.c`` and ``estimating_step.c`` with
the controller, the loops of ``loop/`` and DAQP's C solver, ``affine.c``, the gauge's
``loop/gaugemodule.c``, the funnel attacks' ``loop/funnelmodule.c``, the mode machine's
``followingmodule.c`` with ``following.c``, the slip recursion ``slip.c`` and the facet normals'
``facets.c``) are compiled with ``-fsanitize=address -fno-omit-frame-pointer -g`` into a
temporary folder as modules of their own, and ``tests/_native_asan_driver.py`` throws a few
thousand hostile calls at every entry point in a child that preloads libasan (with Python's
allocator off, so that every allocation of the binding is one AddressSanitizer watches). The
child must exit 0 with no "ERROR: AddressSanitizer" on its stderr. Skipped, with the reason,
only where gcc, libasan or DAQP's sources (unpacked by ``setup.py``) are absent.
"""

from __future__ import annotations

import json
import os
import platform
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest

NATIVE = Path(__file__).resolve().parents[1] / "src" / "rlmpc" / "_native"
DRIVER = Path(__file__).with_name("_native_asan_driver.py")
SANITIZE = ["-fsanitize=address", "-fno-omit-frame-pointer", "-g"]
SEED, CALLS = 20261222, 4000
LOOP = ("slip_binding.c", "slip_run.c", "robot.c", "buffers.c", "gauge_binding.c",
        "gauge.c")  # setup.py's LOOP_SOURCES


def _libasan() -> str | None:
    """libasan's path as gcc reports it, or None without gcc or libasan."""
    if shutil.which("gcc") is None:
        return None
    found = subprocess.run(["gcc", "-print-file-name=libasan.so"], capture_output=True,
                           text=True, timeout=30, check=False).stdout.strip()
    return found if os.path.isabs(found) and os.path.exists(found) else None


LIBASAN = _libasan()
pytestmark = [
    pytest.mark.skipif(shutil.which("gcc") is None, reason="gcc is not installed"),
    pytest.mark.skipif(LIBASAN is None, reason="gcc's libasan is not installed"),
    pytest.mark.skipif(not (NATIVE / "daqp" / "src" / "daqp.c").is_file(),
                       reason="DAQP's C sources are not unpacked (setup.py build_ext does it)"),
]


# the native step's AVX rows of a window's M (window_ldp.c) are built and fuzzed as setup.py
# builds them, where it does
AVX = ["-DRLMPC_DISPATCH_AVX=1"] if platform.machine().lower() in ("x86_64", "amd64") else []


def build(native: Path, folder: Path) -> Path:
    """Compile the binding from ``native`` (a copy of src/rlmpc/_native) with ASan into
    ``folder``: step, affine, gauge, funnel, following, slip and facets, each <EXT_SUFFIX>.
    Returns
    the folder."""
    suffix = sysconfig.get_config_var("EXT_SUFFIX")
    python = sysconfig.get_paths()["include"]
    common = ["gcc", "-shared", "-fPIC", "-O1", "-fvisibility=hidden", *SANITIZE,
              f"-I{python}"]
    daqp = sorted(str(p) for p in (native / "daqp" / "src").glob("*.c"))
    step = [*common, f"-I{native / 'daqp' / 'include'}", f"-I{native}",
            '-DRLMPC_DAQP_VERSION="asan"', "-DPROFILING", *AVX, str(native / "stepmodule.c"),
            str(native / "design_fields.c"), str(native / "step_record.c"),
            str(native / "estimating_step.c"),
            str(native / "controller" / "rlmpc.c"), str(native / "controller" / "window.c"),
            str(native / "controller" / "window_ldp.c"),
            str(native / "controller" / "sample_model.c"), str(native / "controller" / "funnel.c"),
            *(str(native / "loop" / name) for name in LOOP), *daqp, "-lm", "-o",
            str(folder / f"step{suffix}")]
    affine = [*common, str(native / "affine.c"), "-lm", "-o", str(folder / f"affine{suffix}")]
    following = [*common, f"-I{native / 'daqp' / 'include'}", f"-I{native}",
                 f"-I{native / 'controller'}", str(native / "followingmodule.c"),
                 str(native / "design_fields.c"),
                 str(native / "controller" / "following.c"), "-lm", "-o",
                 str(folder / f"following{suffix}")]
    slip = [*common, "-ffp-contract=off", str(native / "slip.c"), "-lm", "-o",
            str(folder / f"slip{suffix}")]
    facets = [*common, "-ffp-contract=off", str(native / "facets.c"), "-lm", "-o",
              str(folder / f"facets{suffix}")]
    gauge = [*common, *(str(native / "loop" / name) for name in
                        ("gaugemodule.c", "gauge_binding.c", "gauge.c")), "-lm", "-o",
             str(folder / f"gauge{suffix}")]
    funnel = [*common, f"-I{native}", *(str(native / "loop" / name) for name in
                                         ("funnelmodule.c", "funnel_run.c", "robot.c",
                                          "buffers.c", "gauge_binding.c", "gauge.c")),
              "-lm", "-o", str(folder / f"funnel{suffix}")]
    for command in (step, affine, following, slip, facets, gauge, funnel):
        done = subprocess.run(command, capture_output=True, text=True, timeout=300, check=False)
        assert done.returncode == 0, done.stderr[-3000:]
    return folder


def fuzz(folder: Path, seed: int = SEED, calls: int = CALLS) -> subprocess.CompletedProcess[str]:
    """The driver over the ASan build in ``folder``, in a child that preloads libasan."""
    assert LIBASAN is not None
    env = {**os.environ, "LD_PRELOAD": LIBASAN, "PYTHONMALLOC": "malloc",
           "ASAN_OPTIONS": "detect_leaks=0:abort_on_error=0:exitcode=99"}
    return subprocess.run([sys.executable, str(DRIVER), str(folder), str(seed), str(calls)],
                          capture_output=True, text=True, timeout=300, env=env, check=False)


@pytest.fixture(scope="module")
def asan_build(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The binding built once with AddressSanitizer, for the tests of this module."""
    return build(NATIVE, tmp_path_factory.mktemp("asan"))


def test_the_binding_survives_a_fuzz_under_address_sanitizer(asan_build: Path) -> None:
    done = fuzz(asan_build)
    assert "ERROR: AddressSanitizer" not in done.stderr, done.stderr[-6000:]
    assert done.returncode == 0, done.stderr[-3000:]
    counts = dict(part.split("=") for part in done.stdout.split())
    assert int(counts["total"]) >= 3000
    for entry in ("Controller", "reset", "step", "record_steps", "step_record", "run_linear", "run_slip", "nominal",
                  "previous", "plan", "sample", "affine_into", "max_affine",
                  "max_products_into", "limit_command", "max_abs_difference", "polar_gauge",
                  "attack", "Machine", "begin_drive", "begin_turn", "prepare", "finish",
                  "state", "Recursion", "Recursion.reset", "Recursion.update",
                  "Recursion.observe", "Recursion.slip", "Recursion.bounded",
                   "Recursion.state", "low_speed_mode", "step_record_built",
                   "facet_normals_into", "gauge_directions_into", "step_estimating",
                   "step_estimating_stepped", "step_estimating_unstepped"):
        assert int(counts[entry]) > 0, entry


# A figure-eight closed loop through the ASan build's raw step: its outputs as hex floats.
EIGHT_RUN = """
import importlib.machinery, importlib.util, json, sys
from pathlib import Path
import numpy as np
from rlmpc.bench.runner import figure_eight_problem
from rlmpc.control.native import controller_spec
from rlmpc.control.robust import RobustLMPC
from rlmpc.control.step import GUARD_TOLERANCE
from rlmpc.model.plant import LinearPlant, draw_disturbances
path = next(Path(sys.argv[1]).glob("step*.so"))
loader = importlib.machinery.ExtensionFileLoader("asan.step", str(path))
module = importlib.util.module_from_spec(
    importlib.util.spec_from_file_location("asan.step", path, loader=loader))
loader.exec_module(module)
eight, steps = figure_eight_problem(), 150
spec = controller_spec(RobustLMPC(eight, native=False), GUARD_TOLERANCE)
controller, e = module.Controller(spec), np.array([-0.10, -0.20, -0.20])
controller.reset(e, None, 0)
plant = LinearPlant(eight.model, draw_disturbances(eight.disturbance, steps, 7))
plant.reset(e)
out, seen = np.zeros(int(spec["outputs"])), []
for k in range(steps):
    controller.step(e, out)
    seen += [float(x).hex() for x in out]
    e = plant.step(k, out[:2].copy())
print(json.dumps({"avx": module.WINDOW_AVX, "outputs": seen}))
"""


@pytest.mark.skipif(not AVX, reason="the AVX window kernels are built on x86-64 only")
def test_the_avx_window_kernels_step_bit_for_bit_as_the_sse2_ones(asan_build: Path) -> None:
    """Built without DAQP's -fassociative-math (as here), the AVX blocks of a window's
    condensation and of its M = C R^-1 (window.c, window_ldp.c) sum the SSE2 pairs' products in
    their order: a figure-eight closed loop gives the same outputs to the last bit with
    RLMPC_NATIVE_NO_AVX set, and neither run reports a memory error."""
    assert LIBASAN is not None
    runs = []
    for avx in (True, False):
        env = {**os.environ, "LD_PRELOAD": LIBASAN, "PYTHONMALLOC": "malloc",
               "ASAN_OPTIONS": "detect_leaks=0:abort_on_error=0:exitcode=99"}
        env.pop("RLMPC_NATIVE_NO_AVX", None)
        if not avx:
            env["RLMPC_NATIVE_NO_AVX"] = "1"
        done = subprocess.run([sys.executable, "-c", EIGHT_RUN, str(asan_build)],
                              capture_output=True, text=True, timeout=300, env=env, check=False)
        assert "ERROR: AddressSanitizer" not in done.stderr, done.stderr[-6000:]
        assert done.returncode == 0, done.stderr[-3000:]
        runs.append(json.loads(done.stdout))
    with_avx, without = runs
    assert without["avx"] == 0
    if with_avx["avx"] == 0:
        pytest.skip("this processor does not run AVX")
    assert with_avx["outputs"] == without["outputs"]


def test_address_sanitizer_reports_a_write_past_a_buffer(tmp_path: Path) -> None:
    """The harness can fail: the same build and preload report a heap overflow."""
    probe = tmp_path / "probe.c"
    probe.write_text("#include <stdlib.h>\nint main(void) { volatile char *p = malloc(8); "
                     "p[8] = 1; free((void *)p); return 0; }\n")
    subprocess.run(["gcc", *SANITIZE, str(probe), "-o", str(tmp_path / "probe")], check=True,
                   capture_output=True, timeout=120)
    done = subprocess.run([str(tmp_path / "probe")], capture_output=True, text=True, timeout=60,
                          env={**os.environ, "ASAN_OPTIONS": "detect_leaks=0"}, check=False)
    assert done.returncode != 0 and "ERROR: AddressSanitizer: heap-buffer-overflow" in done.stderr
