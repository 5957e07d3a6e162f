"""The C step (``rlmpc._native.step``): whether it was built, and the design it reads.

``NativeController(design)`` builds the C step over a designed controller
(:class:`~rlmpc.control.design.ControllerDesign`, the ``design`` of
:class:`~rlmpc.control.controller.LMPC` and :class:`~rlmpc.control.robust.RobustLMPC`);
the extension reads the value's fields with the X-macros generated from its field table
(``_native/controller/rlmpc_fields.h``). Nothing is designed again: the C step runs on the
very matrices the Python step multiplies, so both give the same commands (the test suite
holds them to 1e-12). :func:`controller_spec` gives the same value as a dict of its fields,
for tests that take one apart.

:data:`NATIVE_STEP` says whether the extension was built (it needs a C compiler and DAQP's
sources at install time, see ``setup.py``) and compiled the DAQP that is installed:
:data:`DAQP_VERSION` is the DAQP it compiled in, :data:`INSTALLED_DAQP_VERSION` the ``daqp``
module's; where they differ the Python step is used, with a warning.
"""

from __future__ import annotations

import dataclasses
import importlib.metadata
import warnings
from typing import Any, Protocol

from .design import ControllerDesign, as_mapping

try:
    from .._native import step as _step

    NATIVE_STEP = True
    DAQP_VERSION: str | None = _step.DAQP_VERSION
    NativeController: Any = _step.Controller
except ImportError:  # pragma: no cover - depends on the build
    NATIVE_STEP = False
    DAQP_VERSION = None
    NativeController = None


def _installed_daqp() -> str | None:
    try:
        return importlib.metadata.version("daqp")
    except importlib.metadata.PackageNotFoundError:  # pragma: no cover - a broken install
        return None


INSTALLED_DAQP_VERSION = _installed_daqp()
if NATIVE_STEP and DAQP_VERSION != INSTALLED_DAQP_VERSION:  # pragma: no cover - a mixed install
    # The Python step (the reference) solves with the daqp module, the C step with the DAQP it
    # compiled in: with two versions they need not agree, so the C step is not used.
    warnings.warn(f"rlmpc's native step was built with DAQP {DAQP_VERSION} but daqp "
                  f"{INSTALLED_DAQP_VERSION} is installed; the Python step is used (reinstall "
                  "rlmpc to rebuild it)", RuntimeWarning, stacklevel=2)
    NATIVE_STEP = False

__all__ = ["DAQP_VERSION", "INSTALLED_DAQP_VERSION", "NATIVE_STEP", "Designed",
           "NativeController", "Spec", "controller_spec"]

Spec = dict[str, Any]


class Designed(Protocol):
    """A controller with its design value (LMPC, RobustLMPC)."""

    @property
    def design(self) -> ControllerDesign: ...


def controller_spec(controller: Designed, guard_tolerance: float) -> Spec:
    """``controller.design`` with the guard's tolerance ``guard_tolerance`` (rad/s), as nested
    dicts of its fields (:func:`~rlmpc.control.design.as_mapping`; the C step reads either)."""
    return as_mapping(dataclasses.replace(controller.design,  # type: ignore[arg-type]
                                          guard_tolerance=guard_tolerance))
