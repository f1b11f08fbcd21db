"""Optional effects that make the simulated rig differ from the design model (no ROS).

:class:`PlantEffects` holds them, every one off by default; with all of them off the
batch simulator integrates exactly today's model (:func:`pamplate_sim.plant.derivatives_axis_first`
takes the same code path). docs/model.md ("Effects beyond the design model") gives each
one's equation and source. Each field is a number (both axes, every plant), a pair
``(x, y)``, or an array of shape (2, N) (per axis and plant, what the sampler of
:mod:`pamplate_sim.randomize` draws).

Plant (in the equations of motion):

* ``level_offset`` [rad]: the plate is tilted by this much more than the IMU reads
  (a misaligned IMU or frame): the ball rests where the sensors read ``-level_offset``.
* ``torque_offset`` [N m]: unequal muscles of a pair, a constant torque.
* ``muscle_length`` [m] with ``mean_pressure`` [Pa]: Tondu-Lopez force with the
  contraction the plate angle imposes (``eps = eps0 +- L theta / l0``): the pair's spring
  follows from them (in place of ``plant.muscle_stiffness_x``, ``_y``, the design model's lumped
  value), and the torque gain rises slightly with the angle.
* ``hysteresis`` [Pa]: Bouc-Wen hysteresis of the pressure-force relation, half-width of
  the loop in pressure difference, reached within ``hysteresis_width`` [Pa] of travel.
* valve: ``dead_band`` [V] around neutral, ``gain_asymmetry`` [-] (gain 1 + a above
  neutral, 1 - a below), ``max_pressure_rate`` [Pa/s] (flow saturation),
  ``supply_drop`` [-] (the gain lost at full opening, the supply sagging under flow).
* ``end_stop`` [rad]: the plate's mechanical limit; at it the angle saturates and the
  rate reverses with ``restitution`` [-] (an impact); :class:`pamplate_sim.batch.BatchPlant`
  counts, per axis and plant, the steps that ended at it (``end_stop_steps``).

Sensors (applied by the closed loop's sensor path): ``gyro_scale`` [-] (gyro reads
(1 + s) times the rate), ``touch_nonlinearity`` [-] (a cubic bow of the touchscreen:
``x (1 + k (2 x / w)^2)``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from functools import cached_property
from typing import Any

import numpy as np

#: Extra integrator states per axis that the effects need (the Bouc-Wen hysteresis).
EXTRA_STATES = 2


@dataclass(frozen=True)
class PlantEffects:
    level_offset: Any = 0.0  # [rad]
    torque_offset: Any = 0.0  # [N m]
    muscle_length: Any = 0.0  # [m], 0: the plant's muscle_stiffness_x, _y, no gain rise
    mean_pressure: Any = 3.0e5  # [Pa] mean of the pair's two pressures (with muscle_length)
    hysteresis: Any = 0.0  # [Pa] half-width of the pressure-force loop
    hysteresis_width: Any = 2.0e4  # [Pa] pressure travel over which it builds up
    dead_band: Any = 0.0  # [V] half-width around neutral
    gain_asymmetry: Any = 0.0  # [-]
    max_pressure_rate: Any = math.inf  # [Pa/s]
    supply_drop: Any = 0.0  # [-] gain lost at full opening
    end_stop: Any = math.inf  # [rad]
    restitution: Any = 0.3  # [-] rate kept (reversed) at an end stop
    gyro_scale: Any = 0.0  # [-]
    touch_nonlinearity: Any = 0.0  # [-]

    def __post_init__(self) -> None:
        for f in fields(self):
            value = np.asarray(getattr(self, f.name), dtype=float)
            if np.any(np.isnan(value)):
                raise ValueError(f"effects.{f.name} must be a number, got {value}")
            if f.name in ("level_offset", "torque_offset", "gain_asymmetry", "gyro_scale", "touch_nonlinearity"):
                if not np.all(np.isfinite(value)):
                    raise ValueError(f"effects.{f.name} must be finite, got {value}")
            elif np.any(value < 0):  # the rest are sizes, limits or fractions
                raise ValueError(f"effects.{f.name} must be >= 0, got {value}")
        if np.any(np.abs(self.gain_asymmetry) >= 1) or np.any(np.asarray(self.supply_drop) >= 1):
            raise ValueError("effects.gain_asymmetry and effects.supply_drop must be below 1")
        if np.any(np.asarray(self.hysteresis_width) <= 0) or np.any(np.asarray(self.end_stop) <= 0):
            raise ValueError("effects.hysteresis_width and effects.end_stop must be positive")

    def axis(self, name: str) -> np.ndarray:
        """Field ``name`` as an axis-first array: (2, 1) or (2, N)."""
        value = np.asarray(getattr(self, name), dtype=float)
        if value.ndim == 0:
            return np.full((2, 1), float(value))
        if value.shape == (2,):
            return value.reshape(2, 1)
        if value.ndim == 2 and value.shape[0] == 2:
            return value
        raise ValueError(f"effects.{name} must be a number, a pair (x, y) or shape (2, N), got shape {value.shape}")

    @cached_property
    def has_hysteresis(self) -> bool:
        return bool(np.any(self.axis("hysteresis") > 0))

    @cached_property
    def has_end_stop(self) -> bool:
        return bool(np.any(np.isfinite(self.axis("end_stop"))))


@dataclass(frozen=True)
class EffectTerms:
    """The effects' constants, axis first, as :func:`pamplate_sim.plant.derivatives_axis_first` uses them."""

    level: np.ndarray
    torque_offset: np.ndarray
    stiffness: np.ndarray  # [N m/rad] 4 a (1 - eps0) p0 L^2 A0 / l0; plant.muscle_stiffness_x, _y when off
    gain_rise: np.ndarray  # [1/rad^2] a L^2 / l0^2 / (a (1-eps0)^2 - b): relative gain lost per theta^2
    hysteresis: np.ndarray
    hysteresis_width: np.ndarray
    dead_band: np.ndarray
    gain_asymmetry: np.ndarray
    max_rate: np.ndarray
    supply_drop: np.ndarray
    hysteretic: bool
    rate_limited: bool  # some max_rate is finite


def effect_terms(effects: PlantEffects, params) -> EffectTerms:
    """The constants of ``effects`` on the plant ``params`` (a PlantParams)."""
    a = 3.0 / np.tan(np.asarray(params.braid_angle)) ** 2
    eps0 = np.asarray(params.initial_contraction)
    area = math.pi / 4.0 * np.asarray(params.muscle_diameter) ** 2
    lever = np.asarray(params.lever_arm)
    length = effects.axis("muscle_length")
    with np.errstate(divide="ignore"):
        inverse_length = np.where(length > 0, 1.0 / length, 0.0)
    tondu_lopez = 4.0 * a * (1.0 - eps0) * effects.axis("mean_pressure") * lever**2 * area * inverse_length
    # with a muscle length the effect's Tondu-Lopez spring replaces the plant's lumped one
    stiffness = np.where(length > 0, tondu_lopez, np.asarray(params.springs, dtype=float).reshape(2, -1))
    gain_rise = a * (lever * inverse_length) ** 2 / np.asarray(params.muscle_force_factor)
    return EffectTerms(
        level=effects.axis("level_offset"),
        torque_offset=effects.axis("torque_offset"),
        stiffness=stiffness,
        gain_rise=gain_rise,
        hysteresis=effects.axis("hysteresis"),
        hysteresis_width=effects.axis("hysteresis_width"),
        dead_band=effects.axis("dead_band"),
        gain_asymmetry=effects.axis("gain_asymmetry"),
        max_rate=effects.axis("max_pressure_rate"),
        supply_drop=effects.axis("supply_drop"),
        hysteretic=effects.has_hysteresis,
        rate_limited=bool(np.any(np.isfinite(effects.axis("max_pressure_rate")))),
    )


def muscle_torque(ang: np.ndarray, dp: np.ndarray, z: np.ndarray | None, gain, e: EffectTerms) -> np.ndarray:
    """Torque of the pair [N m]: Tondu-Lopez with the contraction, hysteresis, offset.

    With ``eps_A,B = eps0 -+ L theta / l0`` and ``p_A,B = p0 +- dp / 2`` the pair's
    ``L A0 [p_A (a (1-eps_A)^2 - b) - p_B (a (1-eps_B)^2 - b)]`` is exactly
    ``K dp (1 + gain_rise theta^2) - stiffness theta`` (a polynomial in theta); the
    contraction lowers the force of the muscle that shortens.
    """
    effective = dp if z is None else dp - e.hysteresis * z
    return gain * effective * (1.0 + e.gain_rise * ang * ang) - e.stiffness * ang + e.torque_offset


def valve_opening(u, dead_band):
    """[V] the valve's opening for ``u`` [V off neutral]: nothing within ``dead_band`` of neutral."""
    return np.sign(u) * np.maximum(np.abs(u) - dead_band, 0.0)


def valve_target(u: np.ndarray, c, e: EffectTerms) -> np.ndarray:
    """[Pa] the pressure difference the valve drives towards under u (2, ...) [V]: dead band,
    asymmetric gain, supply drop. A function of u alone: computed once while u is held."""
    u = np.minimum(np.maximum(u, c.valve_min), c.valve_max) - c.valve_neutral
    opening = valve_opening(u, e.dead_band)
    span = np.maximum(c.valve_max - c.valve_neutral, c.valve_neutral - c.valve_min)
    gain = (1.0 + e.gain_asymmetry * np.sign(opening)) * (1.0 - e.supply_drop * np.abs(u) / span)
    return per_axis(c.valve_gain, u.ndim) * gain * opening


def valve_rate(dp: np.ndarray, target: np.ndarray, c, e: EffectTerms) -> np.ndarray:
    """d(dp)/dt [Pa/s] of the valve towards ``target`` (:func:`valve_target`), flow-limited."""
    rate = (target - dp) / c.valve_time_constant
    if e.rate_limited:  # minimum/maximum: np.clip's result at a fraction of its overhead
        rate = np.minimum(np.maximum(rate, -e.max_rate), e.max_rate)
    return held_at_limit(dp, rate, c.pressure_limit)


def per_axis(constant: np.ndarray, ndim: int) -> np.ndarray:
    """A per-axis plant constant (2, *param_shape) shaped to broadcast against an axis-first
    operand of ``ndim`` dimensions, (2, ..., *param_shape)."""
    return constant.reshape(constant.shape[:1] + (1,) * (ndim - constant.ndim) + constant.shape[1:])


def held_at_limit(dp: np.ndarray, rate: np.ndarray, limit) -> np.ndarray:
    """``rate`` of the pressure difference, 0 where ``dp`` is at its limit and the rate
    would push it further (the same sign: rate dp > 0)."""
    return np.where((np.abs(dp) >= limit) & (rate * dp > 0), 0.0, rate)


def hysteresis_rate(z: np.ndarray, dp_rate: np.ndarray, e: EffectTerms) -> np.ndarray:
    """Bouc-Wen (n = 1, beta = gamma = 1/2) on the pressure difference, z in [-1, 1]:
    ``z' = dp'/W (1 - |z|)`` while dp moves the way z points, ``dp'/W`` against it."""
    toward = (dp_rate * z) > 0
    return dp_rate / e.hysteresis_width * np.where(toward, 1.0 - np.abs(z), 1.0)


def end_stops(s: np.ndarray, limit: np.ndarray, restitution: np.ndarray) -> np.ndarray | None:
    """Apply the end stops in place to the axis-first state ``s``; the axes at one (2, N)
    bool, None when no plant is at one."""
    ang, rate = s[4:8:2], s[5:8:2]
    over = np.abs(ang) > limit
    if not over.any():
        return None
    side = np.sign(ang)
    s[4:8:2] = np.where(over, side * limit, ang)
    outward = over & (rate * side > 0)
    s[5:8:2] = np.where(outward, -restitution * rate, rate)
    return over
