"""Progress bars of the long Python-API work: tube designs, scenario files that design many
tubes, certified campaigns.

One convention for all of them: a ``progress`` argument that is True (a bar on stderr),
False (nothing printed) or None, the default: a bar only when stderr is a terminal, so that
logs, pipes and tests stay clean. Bars are tqdm's, written to stderr (stdout keeps the
results), and appear only after ``delay`` seconds, so quick work prints nothing.
"""

from __future__ import annotations

import sys
from typing import Any

from .._checks import show
from ..errors import ParameterError

__all__ = ["DELAY", "progress_bar", "wants_progress"]

DELAY = 1.0  # s: a bar appears only once its work has taken this long


def wants_progress(progress: bool | None) -> bool:
    """Whether to show a bar: ``progress`` itself, or for None whether stderr is a terminal.

    Raises:
        ParameterError: ``progress`` is not True, False or None.
    """
    if progress is not None and not isinstance(progress, bool):
        raise ParameterError(f"progress must be True, False or None (a bar when stderr is a "
                             f"terminal), got {show(progress)}")
    if progress is None:
        isatty = getattr(sys.stderr, "isatty", None)
        try:
            return bool(isatty()) if isatty is not None else False
        except (OSError, ValueError):  # a closed or detached stream
            return False
    return progress


def progress_bar(total: int, unit: str, description: str, progress: bool | None) -> Any:
    """A tqdm bar of ``total`` ``unit`` on stderr, shown after :data:`DELAY` seconds and
    disabled unless :func:`wants_progress` (then every call on it does nothing); close it
    (or use it as a context manager)."""
    show_bar = wants_progress(progress)
    from tqdm import tqdm

    return tqdm(total=total, unit=unit, desc=description, file=sys.stderr,
                disable=not show_bar, delay=DELAY, dynamic_ncols=True, leave=False)
