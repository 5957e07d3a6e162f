"""How much ``rlmpc bench`` measures: :class:`BenchConfig` and the smoke run :data:`QUICK`."""

from __future__ import annotations

from dataclasses import dataclass

from ..errors import ParameterError

__all__ = ["BenchConfig", "QUICK"]


@dataclass(frozen=True)
class BenchConfig:
    """How much to measure.

    Attributes:
        steps: timed steps per entry (after the warm-up), ours and the floor.
        peer_steps: timed steps per peer entry.
        warm_up: untimed steps per entry before timing.
        block: steps an entry runs before the next entry's turn.
        agreement_steps: closed-loop steps on which peers' first inputs are compared.
        design_repeats: offline designs timed (median reported).
        simulation_steps: steps of the throughput run (plant and recording included).
        export_repeats: replays of the paper's 160-step closed loop by the exported C
            controller in its timing loop (and of the stress loop by the exported LMPC and
            standard MPC).
        seed: seed of the disturbance sequences.
        peers: whether to run the peers (they need the ``bench`` extra).
    """

    steps: int = 2000
    peer_steps: int = 2000
    warm_up: int = 200
    block: int = 200
    agreement_steps: int = 200
    design_repeats: int = 30
    simulation_steps: int = 4000
    export_repeats: int = 100
    seed: int = 0
    peers: bool = True

    def __post_init__(self) -> None:
        for name in ("steps", "peer_steps", "block", "agreement_steps", "design_repeats",
                     "simulation_steps", "export_repeats"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ParameterError(f"{name} must be an integer >= 1, got {value!r}")
        if isinstance(self.warm_up, bool) or not isinstance(self.warm_up, int) or self.warm_up < 0:
            raise ParameterError(f"warm_up must be an integer >= 0, got {self.warm_up!r}")


QUICK = BenchConfig(steps=120, peer_steps=12, warm_up=10, block=40, agreement_steps=25,
                    design_repeats=3, simulation_steps=300, export_repeats=2)


"""A smoke run: every entry and output, few steps (figures are not meaningful)."""
