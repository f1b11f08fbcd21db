"""The control law behind one small interface: LQR, and beside it MPC.

No ROS here. :class:`pamplate_control.control_loop.ControlLoop` owns the estimator, the
fail-safe and the feedforward; once a period, when the loop is active, it hands the law a
:class:`LawInput` and applies the :class:`LawOutput`'s voltage, clipped to the valve
range. Every law carries the LQR design of its plant and period (``design``): LQR uses
it as its gain, MPC as its terminal cost and as the command when a solve does not finish
in time. A law is built whole and swapped whole, so a run-time change is validated by
building the new law first (the node refuses the change if that raises ValueError).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from pamplate_control.lqr import LqrDesign

#: (offsets [s] from the time the command takes effect, shape (n,)) ->
#: (x_ref (n, 10), u_ff (n, 2) [V off neutral]): the reference over a horizon.
Preview = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]


@dataclass(frozen=True)
class LawInput:
    """What the loop knows at one period, everything at the time the command takes effect."""

    state: np.ndarray  # (10,) state estimate (SI, state order of pamplate_sim.plant)
    reference: np.ndarray  # (10,) reference state x_ref
    feedforward: np.ndarray  # (2,) [V off neutral] u_ff, with any disturbance compensation
    applied: np.ndarray  # (2,) [V off neutral] the command held since the last period
    preview: Preview  # the reference over a horizon (offset 0 gives reference, feedforward)


@dataclass(frozen=True)
class LawOutput:
    """One period's command and what it cost (ControllerStatus reports it)."""

    u: np.ndarray  # (2,) [V off neutral], before the loop clips it to the valve range
    solve_time: float = 0.0  # [s] wall time of an optimisation (0 for LQR)
    iterations: int = 0  # solver iterations (0 for LQR)
    constraint_active: bool = False  # a constraint of the optimisation was active
    fell_back: bool = False  # the solve failed or ran out of time: the LQR command was used


class ControlLaw(Protocol):
    name: str  # what ControllerStatus.controller says ("lqr", "mpc")
    design: LqrDesign  # the LQR design of this plant and period

    def command(self, law_input: LawInput) -> LawOutput:
        """The valve command for this period."""

    def reset(self) -> None:
        """Forget what was carried between periods (warm starts): the estimator restarted."""


class LqrLaw:
    """u = u_ff - K (x - x_ref)."""

    name = "lqr"

    def __init__(self, design: LqrDesign):
        self.design = design

    def command(self, law_input: LawInput) -> LawOutput:
        return LawOutput(u=law_input.feedforward - self.design.gain @ (law_input.state - law_input.reference))

    def reset(self) -> None:
        pass
