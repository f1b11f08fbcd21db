"""What the loop adds to the law's command for the valves and the muscles (no ROS).

The law asks for an opening u [V off neutral] in the design model, where the pair's
torque is K dp and dp follows K_v u with the valve's lag. Two effects of a real rig
(docs/model.md section 9) break that, and are compensated here when configured
(controller.yaml ``valve.*``):

* the valve's **dead band**: its half-width is added in the command's direction
  (:meth:`ValveCompensation.voltage`, no state);
* the muscles' **hysteresis** (Bouc-Wen, torque K (dp - H z)): :class:`HysteresisCompensator`
  follows dp and z through a model of the valve driven by what was sent, and opens the
  valve so that dp - H z is what the design model's dp would be under the law's command
  (u + H z / K_v while z is saturated). z forgets its past within a few W of travel, so a
  model that drifts from the plant (gain, dead band, flow) catches up on the next large move.

Both are per axis (each axis has its valve and its muscle pair). The estimator is told u,
not what was sent: its model has neither effect.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pamplate_runtime.config import documented


@dataclass(frozen=True)
class ValveCompensation:
    """The valve and muscle effects the loop compensates (controller.yaml ``valve.*``), per axis
    [x, y]: each valve and each muscle pair has its own."""

    dead_band: tuple[float, float] = documented("V", "valves' dead band half-width [x, y], added to the command in "
                                                     "its direction")
    dead_band_smoothing: float = documented("V", "command over which the dead band is ramped in (no chatter at 0)")
    hysteresis: tuple[float, float] = documented("Pa", "muscles' hysteresis H [x, y] (torque K (dp - H z)); "
                                                       "0: not compensated")
    hysteresis_width: tuple[float, float] = documented("Pa", "pressure-difference travel W [x, y] over which the "
                                                             "hysteresis builds up")

    def __post_init__(self) -> None:
        for name, value in vars(self).items():
            if not np.all(np.isfinite(value) & (np.asarray(value) >= 0)):
                raise ValueError(f"valve.{name} must be >= 0, got {value}")
        if not min(self.hysteresis_width) > 0:  # z's rate is dp's over W
            raise ValueError(f"valve.hysteresis_width must be positive, got {list(self.hysteresis_width)}")
        if max(self.dead_band) > 0 and self.dead_band_smoothing <= 0:
            raise ValueError("valve.dead_band_smoothing must be positive with a dead band (a step would chatter)")
        if any(h > 0 and not h < w for h, w in zip(self.hysteresis, self.hysteresis_width, strict=True)):
            # against z the effective pressure moves (1 - H/W) as fast as dp: no inverse at H >= W
            raise ValueError(f"valve.hysteresis {list(self.hysteresis)} must be below valve.hysteresis_width "
                             f"{list(self.hysteresis_width)} on each axis (no inverse otherwise)")

    def voltage(self, u: np.ndarray) -> np.ndarray:
        """[V off neutral] to send for the opening ``u``: u plus the dead band in its direction,
        ramped in over |u| < dead_band_smoothing (the inverse of the dead band outside it)."""
        if max(self.dead_band) == 0:
            return u
        return u + np.asarray(self.dead_band) * np.clip(u / self.dead_band_smoothing, -1.0, 1.0)


NO_COMPENSATION = ValveCompensation((0.0, 0.0), 0.0, (0.0, 0.0), (2.0e4, 2.0e4))


def bouc_wen_step(z: np.ndarray, travel: np.ndarray, width: float) -> np.ndarray:
    """z after dp moved monotonically by ``travel`` [Pa]: ``pamplate_sim.effects.hysteresis_rate``
    integrated exactly (linear in dp while against z, exponential towards +-1 once with it)."""
    direction = np.sign(travel)
    distance = np.abs(travel)
    against = np.where(z * direction < 0, np.minimum(distance, np.abs(z) * width), 0.0)
    z = z + direction * against / width
    rest = distance - against
    return np.where(rest > 0, direction * (1.0 - (1.0 - np.abs(z)) * np.exp(-rest / width)), z)


class HysteresisCompensator:
    """dp and z of both axes, followed from the commands sent as they act on the valves."""

    def __init__(self, compensation: ValveCompensation, valve_gains: tuple[float, float], valve_time_constant: float):
        if not max(compensation.hysteresis) > 0:
            raise ValueError("no hysteresis to compensate (valve.hysteresis is 0)")
        self.hysteresis = np.asarray(compensation.hysteresis)
        self.width = np.asarray(compensation.hysteresis_width)
        self.valve_gains, self.time_constant = np.asarray(valve_gains, dtype=float), valve_time_constant  # [Pa/V] x, y
        self.time: float | None = None  # [s] of the model's state
        self.dp = np.zeros(2)  # [Pa]
        self.z = np.zeros(2)
        self._acting = np.zeros(2)  # [V off neutral] on the valves since self.time

    def advance(self, time: float) -> None:
        """The model to ``time`` under the command acting (the valve's lag, exactly)."""
        if self.time is not None and time > self.time:
            target = self.valve_gains * self._acting
            dp = target + (self.dp - target) * np.exp(-(time - self.time) / self.time_constant)
            self.z = bouc_wen_step(self.z, dp - self.dp, self.width)
            self.dp = dp
        self.time = time if self.time is None else max(self.time, time)

    def opening(self, acting: float, u: np.ndarray) -> np.ndarray:
        """[V off neutral] to open the valves to, from ``acting`` on, for the law's ``u``: the one
        under which dp - H z moves as the design model's dp would under u (the lag towards K_v u).

        d(dp - H z) = (1 - H dz/d(dp)) d(dp), so dp must move 1 / (1 - H dz/d(dp)) times faster
        than the effective pressure is to; with z saturated (|z| = 1, dp moving its way) this is
        u + H z / K_v."""
        self.advance(acting)
        effective = self.dp - self.hysteresis * self.z
        push = self.valve_gains * np.asarray(u, dtype=float) - effective  # tau times its wanted rate
        slope = np.where(push * self.z > 0, 1.0 - np.abs(self.z), 1.0) / self.width  # dz/d(dp)
        return (self.dp + push / (1.0 - self.hysteresis * slope)) / self.valve_gains

    def sent(self, acting: float, voltage: np.ndarray) -> None:
        """``voltage`` [V off neutral] was sent and acts from ``acting`` on."""
        self.advance(acting)
        self._acting = np.asarray(voltage, dtype=float).copy()
