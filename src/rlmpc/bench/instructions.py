"""Instructions per controller step, part by part, counted by callgrind.

``python -m rlmpc.bench.instructions`` exports robust LMPC of each benchmark scenario
(``rlmpc export``, the closed loop on the model), builds its C test program and runs it once
under valgrind's callgrind; it prints, per scenario, the instructions of one step (the
inclusive count of the step function over the test program's steps) and of its parts:
DAQP's LDP update (``daqp_update_ldp``: the QP's bounds into DAQP's least-distance form,
and the working set factored again after a window switch), a new window's R^-1 and
M = C R^-1 (``rlmpc_core_window_ldp``, window_ldp.c), DAQP's solve (``daqp_solve``: the active-set iterations), the
optimality re-check of DAQP's answer, the tube-membership test, the robust output maps of a
trajectory's sample and the window's condensation. Counts do not depend on the machine's
load, so a change of one part shows in its row alone.

Three builds: ``-O3`` (the export's own flags: the total that counts), the same with the
native step's AVX window kernels (``-DRLMPC_DISPATCH_AVX``, taken where the processor runs
AVX: what ``rlmpc._native.step`` runs on such a host) and ``-O3 -fno-inline`` (so that each part
is a function callgrind can attribute; its total is somewhat larger). The
scenario's step runs 160 times (the export's test vectors, from the scenario's first initial
error); every count is divided by 160.
"""

from __future__ import annotations

import argparse
import re
import shutil
import subprocess
import tempfile
from pathlib import Path

from ..control.robust import RobustLMPC
from .scenarios import bench_scenarios

__all__ = ["PARTS", "count_instructions", "main"]

STEPS = 160  # the export's test vectors: steps of the closed loop replayed once
# (row name, function names whose inclusive counts add up to it)
PARTS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("step (total)", ("rlmpc_core_step",)),
    ("DAQP LDP update", ("daqp_update_ldp",)),
    ("window LDP (R^-1, M)", ("rlmpc_core_window_ldp",)),
    ("DAQP solve", ("daqp_solve",)),
    ("optimality re-check", ("qp_is_feasible", "qp_satisfies_bounds")),
    ("tube test", ("inside_tube", "rlmpc_core_tube_contains")),
    ("tube maps", ("tube_maps",)),
    ("window condensation", ("rlmpc_core_condense_window",)),
    ("error model A(k), B(k)", ("rlmpc_core_sample_model",)),
)
_LINE = re.compile(r"^\s*([\d,]+)\s+(?:\([^)]*\)\s+)?(?:\S+?):(\S+)")


def _inclusive_counts(annotated: str) -> dict[str, int]:
    """Function name -> inclusive instructions, from ``callgrind_annotate --inclusive=yes``."""
    counts: dict[str, int] = {}
    for line in annotated.splitlines():
        found = _LINE.match(line)
        if found is not None:
            name = found.group(2)
            # a function is listed once per file name form: keep one count
            counts[name] = max(counts.get(name, 0), int(found.group(1).replace(",", "")))
    return counts


def count_instructions(scenario: str, inline: bool, avx: bool = False) -> dict[str, float]:
    """Instructions per step of each of :data:`PARTS` for robust LMPC of ``scenario`` (a
    name of :func:`~rlmpc.bench.scenarios.bench_scenarios`), built with the export's flags
    (``inline``) or with ``-fno-inline`` besides; ``avx``: with the native step's AVX window
    kernels (where the processor runs them)."""
    from ..export.codegen import export_controller

    for tool in ("cc", "make", "valgrind", "callgrind_annotate"):
        if shutil.which(tool) is None:
            raise RuntimeError(f"counting instructions needs {tool} on the PATH")
    chosen = bench_scenarios()[scenario]
    with tempfile.TemporaryDirectory() as folder:
        out = Path(folder) / "export"
        export_controller(RobustLMPC(chosen.problem, native=False), out, off_model=False,
                          test_steps=STEPS, e0=chosen.initial_errors[0],
                          on_warning=lambda _: None)
        flags = ("EXTRA_CFLAGS=-g" + ("" if inline else " -fno-inline")
                 + (" -DRLMPC_DISPATCH_AVX" if avx else ""))
        subprocess.run(["make", "-s", "-C", str(out), flags, "all"], check=True,
                       capture_output=True, text=True, timeout=900)
        profile = Path(folder) / "callgrind.out"
        subprocess.run(["valgrind", "--tool=callgrind", f"--callgrind-out-file={profile}",
                        str(out / "build" / "test_controller")], check=True,
                       capture_output=True, text=True, timeout=900)
        annotated = subprocess.run(["callgrind_annotate", "--inclusive=yes", "--threshold=100",
                                    str(profile)], check=True, capture_output=True,
                                   text=True, timeout=300).stdout
    counts = _inclusive_counts(annotated)
    return {row: sum(counts.get(name, 0) for name in names) / STEPS for row, names in PARTS}


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="python -m rlmpc.bench.instructions",
                                     description=__doc__.split("\n\n")[0])
    parser.add_argument("--scenarios", nargs="+", default=["paper", "stress", "figure_eight"],
                        help="benchmark scenarios to count (default: all three)")
    arguments = parser.parse_args(argv)
    for scenario in arguments.scenarios:
        attributed = count_instructions(scenario, inline=False)
        total = count_instructions(scenario, inline=True)["step (total)"]
        with_avx = count_instructions(scenario, inline=True, avx=True)["step (total)"]
        print(f"{scenario}: instructions per step (callgrind, {STEPS} steps)")
        print(f"  {'step at -O3 (total)':<28}{total:>10,.0f}")
        print(f"  {'step at -O3, AVX kernels':<28}{with_avx:>10,.0f}")
        for row, value in attributed.items():
            print(f"  {row + ' (-fno-inline)':<28}{value:>10,.0f}")


if __name__ == "__main__":
    main()
