"""Exceptions raised by rlmpc.

Every error the library raises on purpose derives from :class:`RlmpcError`, so a caller (the
CLI among them) can catch one class. Each message names the offending value and says how to
fix it. Errors from SciPy or DAQP are wrapped with ``raise ... from e``.
"""

from __future__ import annotations

__all__ = [
    "CampaignError",
    "ControllerStateError",
    "DependencyError",
    "EmptyTightenedSetError",
    "MeasurementError",
    "NotStabilisableError",
    "ParameterError",
    "RlmpcError",
    "ScenarioError",
    "SetComputationError",
    "ShapeError",
    "SolverError",
]


class RlmpcError(Exception):
    """Base class of every error raised by rlmpc."""


class ParameterError(RlmpcError, ValueError):
    """A parameter is out of its allowed range (slip, pole, horizon, weights, ...)."""


class ShapeError(ParameterError):
    """A vector or matrix does not have the shape the model requires."""


class MeasurementError(RlmpcError, ValueError):
    """A measured state passed to a controller is not finite."""


class ControllerStateError(RlmpcError, RuntimeError):
    """A controller was used out of order (e.g. ``step`` before ``reset``)."""


class NotStabilisableError(RlmpcError):
    """(A, B) has an uncontrollable mode on or outside the unit circle."""


class SetComputationError(RlmpcError):
    """A set computation (minimal RPI approximation, invariance check) failed."""


class EmptyTightenedSetError(SetComputationError):
    """A constraint set tightened by the tube (E - Z or U - K Z) is empty."""


class SolverError(RlmpcError):
    """The QP solver could not be set up (a failed solve is a status, not an error)."""


class ScenarioError(ParameterError):
    """A scenario file is malformed, has an unknown key, or a value of the wrong type or range.

    The message is one line naming the file, the dotted key, the value and the allowed range.
    """


class CampaignError(ParameterError):
    """A Monte Carlo campaign cannot run as asked (e.g. its folder holds another campaign)."""


class DependencyError(RlmpcError, ImportError):
    """An optional dependency is missing; the message names the extra to install."""


class CampaignLockedError(CampaignError):
    """A campaign's folder is held by another running campaign; the message names the owner."""


class DamagedStoreError(CampaignError):
    """A campaign's folder is damaged: its settings file or a finished part is unreadable,
    missing, from another campaign or holds the wrong rows. The message names the file and how
    to recover (delete the part and rerun, or use a new folder)."""


class PathError(ParameterError):
    """A reference path cannot be tracked as given: too few points, duplicate or non-finite
    points, a turn tighter than the robot can follow at its minimum speed, or a file that is
    not a path. The message is one line naming the point (index, position) and the fix."""


__all__ += ["CampaignLockedError", "DamagedStoreError", "PathError"]


class ToolchainError(RlmpcError):
    """The cross toolchain or the emulator for the board harness is missing, or compiling,
    linking or sizing a program for the board failed. The message names the tool and ends
    with the tail of its error output."""


class BoardTimeoutError(RlmpcError, TimeoutError):
    """A program run on the emulated board did not exit within its time limit; the emulator
    was killed. The message gives the limit and the tail of the program's output."""


__all__ += ["BoardTimeoutError", "ToolchainError"]


class OutputPathError(ParameterError):
    """A file or folder rlmpc was asked to write cannot be written as asked: an existing target
    that is not a regular file (a device node, a FIFO, a socket, a folder, or a symbolic link
    to one of these or to nothing), a name longer than the file system holds, or a folder that
    cannot be created. Raised before anything is written; the message names the path, what it
    is and the fix."""


class PeerSetupError(RlmpcError):
    """Making a peer tool's virtual environment for the embedded benchmark failed (``python -m
    venv`` or ``pip install``). The message names the environment, the requirement and ends
    with the tail of the tool's output; a folder made by the failed attempt is removed."""


__all__ += ["OutputPathError", "PeerSetupError"]
