"""``rlmpc bench --embedded --setup-peers``: make each peer's virtual environment, with the
pinned version of :data:`~.environments.PEERS`, before the benchmark runs.

For each peer, in its folder (``build/venv-tinympc`` and ``build/venv-cvxpygen`` by default,
or under a given folder, or where ``--tinympc-venv`` / ``--cvxpygen-venv`` say):

1. an environment whose Python already has the pinned version is kept as it is;
2. otherwise ``python -m venv FOLDER`` (unless FOLDER already is an environment) and
   ``FOLDER/bin/python -m pip install REQUIREMENT``, pip's output passed through, indented;
3. the peer's import is checked (:func:`~.environments.find_peer`).

Every folder is checked before the first one is made (:func:`plan_setup`): an existing
folder that is neither empty nor an environment is refused, never written into. A failure
raises :class:`~rlmpc.errors.PeerSetupError` with the tail of the tool's output; a folder made
by the failed attempt is removed, one that was there before is left as it was found (pip
may have installed part of the requirement into it).
"""

from __future__ import annotations

import collections
import shutil
import subprocess
import sys
import threading
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from ...errors import ParameterError, PeerSetupError
from ...files import show_path
from .environments import PEERS, check_environment, find_peer, peer_python, run_bounded
from .peer_output import quote

__all__ = ["DEFAULT_SETUP_FOLDER", "PIP_TIMEOUT", "PeerPlan", "plan_setup", "setup_peers"]

DEFAULT_SETUP_FOLDER = Path("build")
VENV_TIMEOUT = 300.0  # s for python -m venv (it installs pip: about 5-20 s)
PIP_TIMEOUT = 1800.0  # s for pip install (CVXPYgen pulls CVXPY and its solvers: minutes)
_TAIL_LINES = 15  # lines of a failing tool's output kept in the error
_LINE = 300  # characters of one line kept (and shown) of pip's output


@dataclass(frozen=True)
class PeerPlan:
    """What :func:`setup_peers` does for one peer: its name, folder, and whether the folder
    is already a virtual environment (pip installs into it) or must be made."""

    name: str
    folder: Path
    exists: bool


def plan_setup(folders: dict[str, Path | None], base: Path = DEFAULT_SETUP_FOLDER
               ) -> list[PeerPlan]:
    """The plan for each peer: ``folders[name]`` if given, else ``base / venv-NAME``; every
    folder checked, nothing made.

    Raises:
        ParameterError: a folder that is a file, or a non-empty folder that is not a
            virtual environment (no ``bin/python``), naming it and the fix.
    """
    plans = []
    check_environment(base, "--setup-peers")
    for name, peer in PEERS.items():
        given = folders.get(name)
        option = f"--{name}-venv" if given is not None else "--setup-peers"
        folder = check_environment(given if given is not None
                                   else base / Path(peer.default_folder).name, option)
        exists = peer_python(folder).is_file()
        if folder.is_dir() and not exists and any(folder.iterdir()):
            raise ParameterError(
                f"{option}: {show_path(folder)} is a folder that is not a virtual "
                "environment (no bin/python) and not empty; remove it or give another folder")
        plans.append(PeerPlan(name, folder, exists))
    return plans


def _installed_version(python: Path, distribution: str) -> str | None:
    probe = f"import importlib.metadata as m; print(m.version({distribution!r}))"
    code, output = run_bounded([str(python), "-c", probe], 120.0)
    return output.strip() if code == 0 else None


def _stream(command: list[str], timeout: float, echo: Callable[[str], None]) -> tuple[int, str]:
    """Run ``command``, echoing its output line by line (indented, cut to _LINE characters);
    (its exit code, its last lines). A run past ``timeout`` s is killed (exit code -9)."""
    tail: collections.deque[str] = collections.deque(maxlen=_TAIL_LINES)
    process = subprocess.Popen(command, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                               stderr=subprocess.STDOUT)
    timer = threading.Timer(timeout, process.kill)
    timer.start()
    try:
        assert process.stdout is not None
        for raw in iter(lambda: process.stdout.readline(1 << 16), b""):  # type: ignore[union-attr]
            line = quote(raw, _LINE)
            if line:
                tail.append(line)
                echo(f"  {line}")
        code = process.wait()
    finally:
        timer.cancel()
        if process.poll() is None:
            process.kill()
            process.wait()
    return code, " | ".join(tail)


def _fail(plan: PeerPlan, made: bool, what: str) -> PeerSetupError:
    if made:
        shutil.rmtree(plan.folder, ignore_errors=True)
    left = (f"{plan.folder} was removed" if made else
            f"{plan.folder} was left as it was found, apart from what pip installed")
    requirement = PEERS[plan.name].requirement
    return PeerSetupError(f"setting up {requirement} in {plan.folder} failed: {what}; {left}. "
                          f"Check the network and the Python ({sys.executable}), or "
                          f"{PEERS[plan.name].install_hint(plan.folder)}")


def _setup(plan: PeerPlan, python: str, echo: Callable[[str], None]) -> Path:
    peer = PEERS[plan.name]
    distribution, _, version = peer.requirement.partition("==")
    target = peer_python(plan.folder)
    if plan.exists and _installed_version(target, distribution) == version:
        echo(f"{plan.name}: {peer.requirement} is installed in {plan.folder}; kept")
        return plan.folder
    made = not plan.folder.exists()
    if not plan.exists:
        echo(f"{plan.name}: making the virtual environment {plan.folder} ({python} -m venv)")
        try:
            code, tail = _stream([python, "-m", "venv", str(plan.folder)], VENV_TIMEOUT, echo)
        except OSError as e:
            raise _fail(plan, made, f"{python} could not be run ({quote(str(e), 300)})") from None
        if code != 0:
            raise _fail(plan, made, f"python -m venv exited {code}: {tail or '(no output)'}")
    echo(f"{plan.name}: pip install {peer.requirement} into {plan.folder}")
    try:
        code, tail = _stream([str(target), "-m", "pip", "install", "--disable-pip-version-check",
                              "--progress-bar", "off", peer.requirement], PIP_TIMEOUT, echo)
    except OSError as e:
        raise _fail(plan, made, f"{target} could not be run ({quote(str(e), 300)})") from None
    if code != 0:
        why = f"killed after {PIP_TIMEOUT:g} s" if code == -9 else f"exited {code}"
        raise _fail(plan, made, f"pip install {why}: {tail or '(no output)'}")
    found, reason = find_peer(plan.name, plan.folder)
    if found is None:
        raise _fail(plan, made, f"pip succeeded but the peer does not import: {reason}")
    echo(f"{plan.name}: {peer.requirement} ready in {plan.folder}")
    return plan.folder


def setup_peers(plans: list[PeerPlan], python: str = sys.executable,
                echo: Callable[[str], None] = print) -> dict[str, Path]:
    """Carry out :func:`plan_setup`'s plans (module docstring); the folder of each peer.
    ``python`` makes the environments; ``echo`` takes each line of progress.

    Raises:
        PeerSetupError: venv or pip failed, or the peer does not import afterwards.
    """
    return {plan.name: _setup(plan, python, echo) for plan in plans}
