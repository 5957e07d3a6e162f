"""The exported controller (``rlmpc export``) timed in its own C loop on the host."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

from ..control.robust import RobustLMPC
from ..model.problem import TrackingProblem

__all__ = ["exported_step"]


def exported_step(problem: TrackingProblem, repeats: int) -> dict[str, Any]:
    """The exported robust LMPC (double) timed in a C loop on the host: its test program
    replays the paper's closed loop ``repeats`` times; mean time per step. Reported as
    missing (with the reason) where no C compiler or make is found."""
    import shutil
    import subprocess
    import tempfile

    from ..export.codegen import export_controller

    if shutil.which("cc") is None or shutil.which("make") is None:
        return {"missing": "needs cc and make"}
    with tempfile.TemporaryDirectory() as folder:
        out = Path(folder) / "export"
        export_controller(RobustLMPC(problem, native=False), out, off_model=False)
        flags = f"EXTRA_CFLAGS=-DTEST_REPEAT={repeats}"
        built = subprocess.run(["make", "-s", "-C", str(out), flags, "all"],
                               capture_output=True, text=True, timeout=600)
        if built.returncode != 0:
            return {"missing": f"the export did not build: {built.stderr[-300:]}"}
        run = subprocess.run([str(out / "build" / "test_controller")], capture_output=True,
                             text=True, timeout=600)
    found = re.search(r"worst (\S+) .* ticks (\d+) median_ticks (\d+)", run.stdout)
    if run.returncode != 0 or found is None:
        return {"missing": f"the export's test program failed: {run.stdout[-300:]}"}
    steps = 160 * repeats
    return {"steps": steps, "mean_step_s": int(found.group(2)) * 1e-9 / steps,
            "median_step_s": int(found.group(3)) * 1e-9,
            "worst_difference": float(found.group(1)), "repeats": repeats,
            "note": "the paper's closed loop (on the model, disturbances at the vertices of "
                    "D) replayed; median over the steps of each step's fastest repeat"}
