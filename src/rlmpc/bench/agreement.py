"""How closely two controllers' inputs agree on the same measured errors."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from .._checks import FloatArray

__all__ = ["first_input_agreement"]


def first_input_agreement(ours: Any, peer: Any, errors: Sequence[ArrayLike] | FloatArray
                          ) -> float:
    """max over the steps of |u_ours - u_peer| and |u_bar_ours - u_bar_peer|, in rad/s.

    Both controllers are reset with ``errors[0]`` and stepped on the same measured errors
    (``errors[0]``, ``errors[1]``, ...), so robust controllers propagate the same nominal
    state while their nominal inputs agree.
    """
    sequence = [np.asarray(e, dtype=np.float64) for e in errors]
    if not sequence:
        raise ValueError("first_input_agreement needs at least one measured error")
    ours.reset(sequence[0])
    peer.reset(sequence[0])
    worst = 0.0
    for e in sequence:
        a, b = ours.step(e), peer.step(e)
        worst = max(worst, float(np.max(np.abs(a.feedback - b.feedback))),
                    float(np.max(np.abs(a.nominal_feedback - b.nominal_feedback))))
    return worst
