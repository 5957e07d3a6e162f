"""The virtual environments the embedded peers live in, and running a job script in one.

Neither peer can share rlmpc's environment: ``tinympc`` 0.0.8 pins ``scipy<1.12`` on
Python < 3.13 (which pulls NumPy back to 1.x), and CVXPYgen brings its own CVXPY and
solver stack, kept apart from the ``bench`` extra's CVXPY. Each therefore gets a virtual
environment of its own, by default under the working directory's ``build/``:

.. code-block:: bash

    python -m venv build/venv-tinympc && build/venv-tinympc/bin/pip install "tinympc==0.0.8"
    python -m venv build/venv-cvxpygen && build/venv-cvxpygen/bin/pip install "cvxpygen==1.0.2"

(:data:`PEERS` holds the requirement of each). The benchmark runs a job script of this
package with that environment's Python (:func:`run_job`); the scripts import nothing of
rlmpc. A missing environment, or one without the peer, is a reason string
(:func:`find_peer`), which the benchmark records as the peer's ``missing``.
"""

from __future__ import annotations

import json
import os
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

__all__ = ["PEERS", "PeerEnvironment", "find_peer", "run_job"]

JOBS = Path(__file__).resolve().parent  # the job scripts sit beside this module


@dataclass(frozen=True)
class PeerEnvironment:
    """A peer's virtual environment: its name, requirement, default folder and job script."""

    name: str
    requirement: str
    default_folder: str  # relative to the working directory
    module: str  # the package whose import proves the peer is installed
    script: str  # the job script's file name, beside this module

    def install_hint(self, folder: Path) -> str:
        return (f"create it with: python -m venv {folder} && {folder}/bin/pip install "
                f'"{self.requirement}"')


PEERS: dict[str, PeerEnvironment] = {
    "tinympc": PeerEnvironment("tinympc", "tinympc==0.0.8", "build/venv-tinympc", "tinympc",
                               "tinympc_job.py"),
    "cvxpygen": PeerEnvironment("cvxpygen", "cvxpygen==1.0.2", "build/venv-cvxpygen",
                                "cvxpygen", "cvxpygen_job.py"),
}


def _python(folder: Path) -> Path:
    return folder / ("Scripts/python.exe" if os.name == "nt" else "bin/python")


def find_peer(name: str, folder: Path | str | None = None) -> tuple[Path | None, str | None]:
    """(the peer's Python, None) or (None, why it is missing, with how to install it).

    ``folder`` is the virtual environment (default :attr:`PeerEnvironment.default_folder`
    under the working directory). The peer counts as installed when that Python imports
    its package.
    """
    peer = PEERS[name]
    where = Path(peer.default_folder if folder is None else folder)
    python = _python(where)
    if not python.is_file():
        return None, f"no virtual environment at {where}; {peer.install_hint(where)}"
    try:
        probe = subprocess.run([str(python), "-c", f"import {peer.module}"],
                               capture_output=True, text=True, timeout=120, check=False)
    except (OSError, subprocess.SubprocessError) as e:
        return None, f"{python} could not be run: {e}"
    if probe.returncode != 0:
        tail = probe.stderr.strip().splitlines()[-1:] or ["(no message)"]
        return None, (f"{python} cannot import {peer.module} ({tail[0]}); "
                      f"{peer.install_hint(where)}")
    return python, None


def run_job(python: Path, name: str, job: dict[str, Any], timeout: float = 900.0
            ) -> dict[str, Any]:
    """Run the peer's job script with ``python`` on ``job``; its JSON result.

    The result always has a ``status``: ``"ok"``, or what failed (the script's own report,
    its exit and error output, or the timeout).
    """
    script = JOBS / PEERS[name].script
    with tempfile.TemporaryDirectory(prefix=f"rlmpc-{name}-job-") as folder:
        job_file, result_file = Path(folder) / "job.json", Path(folder) / "result.json"
        job_file.write_text(json.dumps(job))
        try:
            run = subprocess.run([str(python), str(script), str(job_file), str(result_file)],
                                 capture_output=True, text=True, timeout=timeout, check=False)
        except subprocess.TimeoutExpired:
            return {"status": f"failed: {name} job did not finish within {timeout:g} s"}
        except OSError as e:
            return {"status": f"failed: could not run {python}: {e}"}
        if not result_file.is_file():
            return {"status": f"failed: {name} job exited {run.returncode} without a result: "
                              f"{run.stderr.strip()[-500:]}"}
        result: dict[str, Any] = json.loads(result_file.read_text())
    return result
