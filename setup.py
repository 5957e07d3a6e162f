"""Build the optional C parts of rlmpc; the package works without them.

- ``rlmpc._native.affine``: the small affine kernels of :mod:`rlmpc.affine`.
- ``rlmpc._native.slip``: the slip estimator's recursion (:mod:`rlmpc.model.estimation`).
- ``rlmpc._native.facets``: the facet normals of a zonotope in R^3
  (:mod:`rlmpc.sets.facet_normals`).
- ``rlmpc._native.gauge``: the tube gauge by the polar climb of :mod:`rlmpc.sets.gauge_table`.
- ``rlmpc._native.funnel``: the attacks on a slip certificate of
  :mod:`rlmpc.studies.slip_attack`, the robot and the adversaries in C.
- ``rlmpc._native.step``: the whole controller step (``src/rlmpc/_native/controller``) with
  DAQP's C solver compiled in. DAQP's sources are not part of this repository: they are taken
  from DAQP's source distribution of the pinned version (``DAQP_VERSION``, the same as the
  ``daqp`` requirement), found in ``$RLMPC_DAQP_SDIST`` (a ``.tar.gz``) or fetched with pip
  into ``build/``, and unpacked into ``src/rlmpc/_native/daqp`` (ignored by git, shipped in
  the wheel for ``rlmpc export``). Without them, or without a compiler, the Python step is used.
"""

import os
import platform
import shutil
import subprocess
import sys
import tarfile
from pathlib import Path

from setuptools import Extension, setup

DAQP_VERSION = "0.11.0"
HERE = Path(__file__).parent.resolve()
NATIVE = Path("src/rlmpc/_native")
DAQP_DIR = HERE / NATIVE / "daqp"
# DAQP's own build flags (its setup.py), so the native step rounds as the daqp module does
DAQP_FLAGS = ["-O3", "-DPROFILING", "-fassociative-math", "-fno-signed-zeros",
              "-fno-trapping-math"]


def _sdist() -> Path | None:
    given = os.environ.get("RLMPC_DAQP_SDIST")
    if given:
        return Path(given)
    cache = HERE / "build" / "daqp-sdist"
    found = sorted(cache.glob(f"daqp-{DAQP_VERSION}.tar.gz"))
    if found:
        return found[0]
    cache.mkdir(parents=True, exist_ok=True)
    try:
        subprocess.run([sys.executable, "-m", "pip", "download", "--quiet", "--no-deps",
                        "--no-binary", ":all:", f"daqp=={DAQP_VERSION}", "-d", str(cache)],
                       check=True, timeout=300)
    except (OSError, subprocess.SubprocessError) as e:
        print(f"rlmpc: DAQP {DAQP_VERSION}'s sources could not be fetched ({e}); the native "
              "step is not built", file=sys.stderr)
        return None
    found = sorted(cache.glob(f"daqp-{DAQP_VERSION}.tar.gz"))
    return found[0] if found else None


def _daqp_sources() -> bool:
    """Unpack DAQP's csrc (and its licence) into src/rlmpc/_native/daqp; True if there."""
    stamp = DAQP_DIR / "VERSION"
    if stamp.is_file() and stamp.read_text().strip() == DAQP_VERSION:
        return True
    sdist = _sdist()
    if sdist is None or not sdist.is_file():
        return False
    shutil.rmtree(DAQP_DIR, ignore_errors=True)
    prefix = f"daqp-{DAQP_VERSION}/"
    with tarfile.open(sdist) as archive:
        for member in archive.getmembers():
            name = member.name
            if not member.isfile() or not name.startswith(prefix):
                continue
            inner = name[len(prefix):]
            keep = (inner == "LICENSE" or (inner.startswith(("csrc/src/", "csrc/include/"))
                                           and inner.endswith((".c", ".h"))))
            if not keep:
                continue
            target = DAQP_DIR / inner.replace("csrc/", "", 1)
            target.parent.mkdir(parents=True, exist_ok=True)
            source = archive.extractfile(member)
            assert source is not None  # a regular file
            target.write_bytes(source.read())
    stamp.write_text(DAQP_VERSION + "\n")
    return (DAQP_DIR / "src" / "daqp.c").is_file()


# a window's M = diag(s) C R^-1 with AVX where the processor has it, chosen at import
# (window_ldp.c): built beside the plain code by gcc or clang on x86-64
SIMD_MACROS = ([("RLMPC_DISPATCH_AVX", "1")]
               if platform.machine().lower() in ("x86_64", "amd64") and os.name == "posix"
               else [])

# the closed loops on the exact robot (rlmpc.studies.slip_runs), compiled into the step
LOOP_SOURCES = ("slip_binding.c", "slip_run.c", "robot.c", "buffers.c", "gauge_binding.c",
                "gauge.c")
extensions = [
    Extension(
        "rlmpc._native.affine",
        sources=[str(NATIVE / "affine.c")],
        extra_compile_args=["-O3"],
        optional=True,  # no compiler: fall back to the NumPy kernels
    ),
    Extension(
        "rlmpc._native.gauge",
        sources=[str(NATIVE / "loop" / name)
                 for name in ("gaugemodule.c", "gauge_binding.c", "gauge.c")],
        extra_compile_args=["-O3"],
        optional=True,  # no compiler: every direction is visited (rlmpc.sets.gauge_table)
    ),
    Extension(
        "rlmpc._native.funnel",
        sources=[str(NATIVE / "loop" / name)
                 for name in ("funnelmodule.c", "funnel_run.c", "robot.c", "buffers.c",
                              "gauge_binding.c", "gauge.c")],
        include_dirs=[str(NATIVE)],
        extra_compile_args=["-O3"],
        optional=True,  # no compiler: rlmpc.studies.slip_attack runs in Python
    ),
]
extensions.append(Extension(
    "rlmpc._native.slip",
    sources=[str(NATIVE / "slip.c")],
    # no fused multiply-add: the slip recursion rounds as the Python reference does
    extra_compile_args=["-O2", "-ffp-contract=off"],
    optional=True,  # no compiler: the Python recursion is the one used
))
extensions.append(Extension(
    "rlmpc._native.facets",
    sources=[str(NATIVE / "facets.c")],
    # no fused multiply-add: the normals round as NumPy's do, to the last bit
    extra_compile_args=["-O2", "-ffp-contract=off"],
    optional=True,  # no compiler: NumPy enumerates the facets (rlmpc.sets.facet_normals)
))
if _daqp_sources():
    daqp_c = sorted(str((NATIVE / "daqp" / "src" / p.name)) for p in (DAQP_DIR / "src").glob("*.c"))
    extensions.append(Extension(
        "rlmpc._native.step",
        sources=[str(NATIVE / "stepmodule.c"), str(NATIVE / "design_fields.c"),
                 str(NATIVE / "step_record.c"),
                 str(NATIVE / "estimating_step.c"), str(NATIVE / "controller" / "rlmpc.c"),
                 str(NATIVE / "controller" / "window.c"),
                 str(NATIVE / "controller" / "window_ldp.c"),
                 str(NATIVE / "controller" / "sample_model.c"),
                 str(NATIVE / "controller" / "funnel.c"),
                 *(str(NATIVE / "loop" / name) for name in LOOP_SOURCES), *daqp_c],
        include_dirs=[str(NATIVE / "daqp" / "include"), str(NATIVE)],
        define_macros=[("RLMPC_DAQP_VERSION", f'"{DAQP_VERSION}"'), *SIMD_MACROS],
        extra_compile_args=DAQP_FLAGS,
        optional=True,  # no compiler: the Python step is the one used
    ))
    extensions.append(Extension(  # the mode machine of a followed path (rlmpc.control.following_step)
        "rlmpc._native.following",
        sources=[str(NATIVE / "followingmodule.c"), str(NATIVE / "design_fields.c"),
                 str(NATIVE / "controller" / "following.c")],
        include_dirs=[str(NATIVE / "daqp" / "include"), str(NATIVE), str(NATIVE / "controller")],
        extra_compile_args=["-O2", "-Wall", "-Wextra"],
        optional=True,  # no compiler: the Python machine is the one used
    ))

setup(ext_modules=extensions)
