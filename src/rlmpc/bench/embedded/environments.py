"""The virtual environments the embedded peers live in, and running a job script in one.

Neither peer can share rlmpc's environment: ``tinympc`` 0.0.8 pins ``scipy<1.12`` on
Python < 3.13 (which pulls NumPy back to 1.x), and CVXPYgen brings its own CVXPY and
solver stack, kept apart from the ``bench`` extra's CVXPY. Each therefore gets a virtual
environment of its own, by default under the working directory's ``build/``:

.. code-block:: bash

    python -m venv build/venv-tinympc && build/venv-tinympc/bin/pip install "tinympc==0.0.8"
    python -m venv build/venv-cvxpygen && build/venv-cvxpygen/bin/pip install "cvxpygen==1.0.2"

(:data:`PEERS` holds the requirement of each; ``rlmpc bench --embedded --setup-peers`` runs
these commands, :mod:`.setup`). The benchmark runs a job script of this package with that
environment's Python (:func:`run_job`); the scripts import nothing of rlmpc. A missing
environment, or one without the peer, is a reason string (:func:`find_peer`), which the
benchmark records as the peer's ``missing``.

A peer's Python is not trusted: its stdout and stderr go to files of which only an excerpt
is read (:func:`~.peer_output.read_excerpt`), and its result is read by
:func:`~.peer_output.read_result`; a result that is not what the job script writes is a
failed ``status``, never an exception.
"""

from __future__ import annotations

import json
import os
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ...errors import ParameterError
from ...files import check_name, show_path
from .peer_output import PeerOutputError, quote, read_excerpt, read_result

__all__ = ["PEERS", "PeerEnvironment", "check_environment", "find_peer", "peer_python",
           "run_bounded", "run_job"]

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


def peer_python(folder: Path) -> Path:
    """The Python of the virtual environment at ``folder``."""
    return folder / ("Scripts/python.exe" if os.name == "nt" else "bin/python")


def check_environment(folder: Path | str, what: str) -> Path:
    """``folder`` if it can name a peer's virtual environment: a path the file system can
    hold that is a folder or nothing yet (a missing one is reported as the peer's
    ``missing``, or made by ``--setup-peers``). Checked before the benchmark starts.

    Raises:
        ParameterError: naming ``what`` (e.g. ``--tinympc-venv``) and the fix.
    """
    if not str(folder).strip():  # before Path(""), which is the working directory
        raise ParameterError(f"{what} is empty; give the folder of a virtual environment, "
                             "e.g. build/venv-tinympc")
    folder = Path(folder)
    check_name(folder, what)
    if os.path.lexists(folder) and not folder.is_dir():
        raise ParameterError(f"{what} {show_path(folder)} is a file, not the folder of "
                             "a virtual environment; give its folder (the one holding "
                             "bin/python)")
    return folder


def run_bounded(command: list[str], timeout: float) -> tuple[int | None, str]:
    """Run ``command`` with its stdout and stderr in a temporary file; (its exit code, or None
    if it did not finish within ``timeout`` s and was killed, and an excerpt of its output,
    whatever its size). OSError if it cannot be started."""
    with tempfile.TemporaryDirectory(prefix="rlmpc-peer-") as folder:
        log = Path(folder) / "output"
        with open(log, "wb") as stream:
            try:
                run = subprocess.run(command, stdin=subprocess.DEVNULL, stdout=stream,
                                     stderr=subprocess.STDOUT, timeout=timeout, check=False)
            except subprocess.TimeoutExpired:
                return None, read_excerpt(log)
        return run.returncode, read_excerpt(log)


def find_peer(name: str, folder: Path | str | None = None) -> tuple[Path | None, str | None]:
    """(the peer's Python, None) or (None, why it is missing, with how to install it).

    ``folder`` is the virtual environment (default :attr:`PeerEnvironment.default_folder`
    under the working directory). The peer counts as installed when that Python imports
    its package.
    """
    peer = PEERS[name]
    where = Path(peer.default_folder if folder is None else folder)
    python = peer_python(where)
    if not python.is_file():
        return None, f"no virtual environment at {where}; {peer.install_hint(where)}"
    try:
        code, output = run_bounded([str(python), "-c", f"import {peer.module}"], 120.0)
    except OSError as e:
        return None, f"{python} could not be run: {quote(str(e), 300)}"
    if code != 0:
        why = "did not finish within 120 s" if code is None else (output or "(no message)")
        return None, f"{python} cannot import {peer.module} ({why}); {peer.install_hint(where)}"
    return python, None


def run_job(python: Path, name: str, job: dict[str, Any], timeout: float = 900.0
            ) -> dict[str, Any]:
    """Run the peer's job script with ``python`` on ``job``; its JSON result.

    The result always has a text ``status``: ``"ok"``, or what failed as one line of
    bounded length (the script's own report, its exit and an excerpt of its output, a result
    that is not a JSON object with a status, or the timeout). The rest of an ``"ok"`` result
    is the peer's: its caller checks its shape (:mod:`.peer_output`).
    """
    script = JOBS / PEERS[name].script
    with tempfile.TemporaryDirectory(prefix=f"rlmpc-{name}-job-") as folder:
        job_file, result_file = Path(folder) / "job.json", Path(folder) / "result.json"
        job_file.write_text(json.dumps(job))
        try:
            code, output = run_bounded(
                [str(python), str(script), str(job_file), str(result_file)], timeout)
        except OSError as e:
            return {"status": f"failed: could not run {python}: {quote(str(e), 300)}"}
        if code is None:
            return {"status": f"failed: {name} job did not finish within {timeout:g} s: "
                              f"{output}"}
        if not result_file.is_file():
            return {"status": f"failed: {name} job exited {code} without a result: "
                              f"{output or '(no output)'}"}
        try:
            result = read_result(result_file)
        except PeerOutputError as e:
            return {"status": f"failed: {name} job (exit {code}): {e}"}
    if result["status"] != "ok":
        result = {"status": quote(result["status"])}  # the peer's own report, one line
    return result
