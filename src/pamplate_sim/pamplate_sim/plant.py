"""Nonlinear model of the PAM-actuated ball-and-plate rig, and its linearization.

No ROS here: the simulator node, the controller design, the batch API and the
benchmarks all call these functions. The derivation, and every place where it
departs from the paper's printed equations, is in ``docs/model.md``; in short:

* The plate is two decoupled ball-and-beam systems (paper Sec. 3). Axis x has the
  ball position ``x`` and the plate angle ``theta_x`` (paper q1, q3) with the plate
  inertia ``m_p w^2 / 12``; axis y has ``y``, ``theta_y`` (q2, q4) and
  ``m_p l^2 / 12``. A positive angle raises the + edge, so the ball rolls to -x.
* Per axis, from the Lagrangian of Eqs. 1-16 (ball spin taken as xdot / r, Eq. 9)::

    (m_b + J_b/r^2) xdd - m_b r thdd - m_b x thd^2 + m_b g sin(th) = 0
    (J_p + m_b r^2 + m_b x^2) thdd - m_b r xdd + 2 m_b x xd thd
        + m_b g (x cos(th) - r sin(th)) = T

  The paper's Eq. 17 prints ``m_b r q3_dot`` where the Lagrangian gives the angular
  acceleration, and uses ``w`` for both axes' inertia (Eq. 5 has ``l`` for axis 2).
* Muscle torque ``T = K dp`` (Eq. 18) with ``dp = p_A - p_B`` of the antagonistic
  pair and ``K = (pi/4) L D0^2 [3 (1-eps0)^2 / tan^2(alpha0) - 1/sin^2(alpha0)]``:
  the Tondu-Lopez static force of one muscle times the lever arm. The paper's Eq. 19
  has tan^2 and sin^2 in the numerators (a muscle force ~30x too small for a
  DMSP-10) and pi/2, which counts dp as each muscle's deviation (half p_A - p_B).
* Valve and muscle pressure: first-order lag (Eq. 20),
  ``tau_v dp_dot + dp = K_v (u - u_neutral)``, with u clipped to the valve's input
  range and |dp| held within the supply pressure.

All functions broadcast over leading axes: a state of shape (..., 10) with a
control of shape (..., 2) and parameters whose fields are floats or arrays of the
leading shape, which is what the batch simulator uses.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np
import yaml

#: State vector order (the paper's Eq. 23).
STATE_NAMES = (
    "x",
    "x_dot",
    "y",
    "y_dot",
    "theta_x",
    "theta_x_dot",
    "theta_y",
    "theta_y_dot",
    "dp_x",
    "dp_y",
)
STATE_SIZE = len(STATE_NAMES)
INPUT_NAMES = ("valve_x", "valve_y")

#: Index of (position, velocity, angle, angular rate, pressure) for each axis.
AXIS_X = (0, 1, 4, 5, 8)
AXIS_Y = (2, 3, 6, 7, 9)


@dataclass(frozen=True)
class PlantParams:
    """Physical parameters; field names are the keys under ``plant:`` in the YAML."""

    ball_mass: float  # m_b [kg]
    ball_radius: float  # r [m]
    plate_mass: float  # m_p [kg]
    plate_width: float  # w [m], along x
    plate_length: float  # l [m], along y
    gravity: float  # g [m/s^2]
    muscle_diameter: float  # D_0 [m]
    braid_angle: float  # alpha_0 [rad]
    initial_contraction: float  # epsilon_0 [-]
    lever_arm: float  # L [m]
    valve_gain: float  # K_v [Pa/V]
    valve_time_constant: float  # tau_v [s]
    valve_neutral_voltage: float  # [V]
    valve_min_voltage: float  # [V]
    valve_max_voltage: float  # [V]
    pressure_difference_limit: float  # [Pa]

    def __post_init__(self) -> None:
        for f in fields(self):
            value = np.asarray(getattr(self, f.name), dtype=float)
            if not np.all(np.isfinite(value)):
                raise ValueError(f"plant.{f.name} must be finite, got {value}")
            if f.name not in ("valve_min_voltage", "valve_neutral_voltage") and np.any(value <= 0):
                raise ValueError(f"plant.{f.name} must be positive, got {value}")
        if np.any(np.asarray(self.braid_angle) >= math.pi / 2):
            raise ValueError(f"plant.braid_angle must be below pi/2 rad, got {self.braid_angle}")
        if np.any(np.asarray(self.initial_contraction) >= 1):
            raise ValueError(f"plant.initial_contraction must be below 1, got {self.initial_contraction}")
        lo, mid, hi = self.valve_min_voltage, self.valve_neutral_voltage, self.valve_max_voltage
        if not np.all((np.asarray(lo) < mid) & (np.asarray(mid) < hi)):
            raise ValueError(
                "plant.valve_min_voltage < plant.valve_neutral_voltage < plant.valve_max_voltage "
                f"must hold, got {lo}, {mid}, {hi}"
            )
        if np.any(self.muscle_force_factor <= 0):
            raise ValueError(
                "plant.braid_angle and plant.initial_contraction give a muscle that cannot pull "
                "(3 (1-eps0)^2 / tan^2(alpha0) - 1/sin^2(alpha0) <= 0)"
            )

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any]) -> PlantParams:
        names = {f.name for f in fields(cls)}
        unknown = sorted(set(values) - names)
        missing = sorted(names - set(values))
        if unknown:
            raise ValueError(f"unknown plant parameter(s): {', '.join('plant.' + n for n in unknown)}")
        if missing:
            raise ValueError(f"missing plant parameter(s): {', '.join('plant.' + n for n in missing)}")
        converted = {}
        for name in names:
            value = values[name]
            if isinstance(value, bool) or not isinstance(value, (int, float, np.ndarray, np.floating)):
                raise ValueError(f"plant.{name} must be a number, got {value!r}")
            converted[name] = value if isinstance(value, np.ndarray) else float(value)
        return cls(**converted)

    # Derived quantities -----------------------------------------------------------

    @property
    def ball_inertia(self) -> float:
        """J_b = 2/5 m_b r^2 [kg m^2], solid sphere."""
        return 0.4 * self.ball_mass * self.ball_radius**2

    @property
    def plate_inertia_x(self) -> float:
        """Plate inertia of beam x (about the axis that tilts it along x) [kg m^2]."""
        return self.plate_mass * self.plate_width**2 / 12.0

    @property
    def plate_inertia_y(self) -> float:
        return self.plate_mass * self.plate_length**2 / 12.0

    @property
    def muscle_force_factor(self) -> float:
        """3 (1-eps0)^2 / tan^2(alpha0) - 1 / sin^2(alpha0) [-] (Tondu-Lopez)."""
        a0 = np.asarray(self.braid_angle)
        return 3.0 * (1.0 - self.initial_contraction) ** 2 / np.tan(a0) ** 2 - 1.0 / np.sin(a0) ** 2

    @property
    def torque_gain(self) -> float:
        """K in T = K (p_A - p_B) [N m / Pa], the same for both pairs."""
        return math.pi / 4.0 * self.lever_arm * self.muscle_diameter**2 * self.muscle_force_factor

    @property
    def voltage_span(self) -> tuple[float, float]:
        """Largest valve-voltage excursion below and above neutral [V]."""
        return (
            self.valve_neutral_voltage - self.valve_min_voltage,
            self.valve_max_voltage - self.valve_neutral_voltage,
        )

    def stacked(self, others: list[PlantParams]) -> PlantParams:
        """Parameters of ``[self, *others]`` as arrays, for the batch simulator."""
        every = [self, *others]
        return PlantParams(**{f.name: np.array([getattr(p, f.name) for p in every]) for f in fields(self)})


def load_plant_params(path: str | Path) -> PlantParams:
    """Read ``plant:`` from a ROS parameters file (``/**: ros__parameters: plant:``)."""
    with open(path) as stream:
        document = yaml.safe_load(stream)
    try:
        values = document["/**"]["ros__parameters"]["plant"]
    except (KeyError, TypeError):
        raise ValueError(f"{path}: expected '/**: ros__parameters: plant:' with the plant parameters") from None
    try:
        return PlantParams.from_mapping(values)
    except ValueError as error:
        raise ValueError(f"{path}: {error}") from None


def clip_voltage(u: np.ndarray, params: PlantParams) -> np.ndarray:
    """Valve input voltages clipped to the valve's range [V]."""
    return np.clip(u, params.valve_min_voltage, params.valve_max_voltage)


def _axis_accelerations(pos, vel, ang, rate, torque, plate_inertia, p: PlantParams):
    """Solve the axis's 2x2 mass matrix for (ball acceleration, plate angular acceleration)."""
    mb, r, g = p.ball_mass, p.ball_radius, p.gravity
    m11 = mb + p.ball_inertia / r**2
    m12 = -mb * r
    m22 = plate_inertia + mb * r**2 + mb * pos**2
    f1 = mb * pos * rate**2 - mb * g * np.sin(ang)
    f2 = torque - 2.0 * mb * pos * vel * rate - mb * g * (pos * np.cos(ang) - r * np.sin(ang))
    det = m11 * m22 - m12 * m12
    return (m22 * f1 - m12 * f2) / det, (m11 * f2 - m12 * f1) / det


def pressure_rate(dp: np.ndarray, u: np.ndarray, p: PlantParams) -> np.ndarray:
    """d(dp)/dt of the valve lag, stopped at the pressure-difference limit [Pa/s]."""
    u = clip_voltage(u, p)
    rate = (p.valve_gain * (u - p.valve_neutral_voltage) - dp) / p.valve_time_constant
    limit = p.pressure_difference_limit
    held = ((dp >= limit) & (rate > 0)) | ((dp <= -limit) & (rate < 0))
    return np.where(held, 0.0, rate)


def derivatives(state: np.ndarray, u: np.ndarray, p: PlantParams) -> np.ndarray:
    """Time derivative of the nonlinear state; ``u`` are the two valve voltages [V]."""
    s = np.asarray(state, dtype=float)
    u = np.asarray(u, dtype=float)
    out = np.empty(np.broadcast_shapes(s.shape, u.shape[:-1] + (STATE_SIZE,)))
    dp = s[..., 8:10]
    torque = p.torque_gain * np.clip(dp, -p.pressure_difference_limit, p.pressure_difference_limit)
    for k, (inertia, (i_pos, i_vel, i_ang, i_rate, _)) in enumerate(
        ((p.plate_inertia_x, AXIS_X), (p.plate_inertia_y, AXIS_Y))
    ):
        acc, ang_acc = _axis_accelerations(
            s[..., i_pos], s[..., i_vel], s[..., i_ang], s[..., i_rate], torque[..., k], inertia, p
        )
        out[..., i_pos] = s[..., i_vel]
        out[..., i_vel] = acc
        out[..., i_ang] = s[..., i_rate]
        out[..., i_rate] = ang_acc
    out[..., 8:10] = pressure_rate(dp, u, p)
    return out


def total_energy(state: np.ndarray, p: PlantParams) -> np.ndarray:
    """Kinetic plus potential energy of plate and ball [J] (Eqs. 5, 7, 15)."""
    s = np.asarray(state, dtype=float)
    mb, r, g = p.ball_mass, p.ball_radius, p.gravity
    energy = 0.0
    for inertia, (i_pos, i_vel, i_ang, i_rate, _) in ((p.plate_inertia_x, AXIS_X), (p.plate_inertia_y, AXIS_Y)):
        pos, vel, ang, rate = s[..., i_pos], s[..., i_vel], s[..., i_ang], s[..., i_rate]
        kinetic = 0.5 * inertia * rate**2 + 0.5 * (mb + p.ball_inertia / r**2) * vel**2
        kinetic = kinetic + 0.5 * mb * ((r**2 + pos**2) * rate**2 - 2.0 * r * vel * rate)
        potential = mb * g * (pos * np.sin(ang) + r * np.cos(ang))
        energy = energy + kinetic + potential
    return energy


def ball_on_plate(state: np.ndarray, p: PlantParams) -> np.ndarray:
    """True while the ball's centre is over the plate (|x| <= w/2, |y| <= l/2)."""
    s = np.asarray(state, dtype=float)
    return (np.abs(s[..., 0]) <= p.plate_width / 2) & (np.abs(s[..., 2]) <= p.plate_length / 2)


def linear_model(p: PlantParams, simplified: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Continuous-time (A, B) at the level, centred equilibrium.

    Input is the valve voltage off neutral [V]. ``simplified=True`` is the paper's
    Eq. 22 (ball dynamics neglected in the plate equation, m_b << m_p); the default
    solves the full linearized Eq. 21 (its third line should read ``- m_b r q1_ddot``),
    which is the exact Jacobian of :func:`derivatives`.
    """
    mb, r, g = p.ball_mass, p.ball_radius, p.gravity
    a = np.zeros((STATE_SIZE, STATE_SIZE))
    b = np.zeros((STATE_SIZE, 2))
    for k, (inertia, (i_pos, i_vel, i_ang, i_rate, i_dp)) in enumerate(
        ((p.plate_inertia_x, AXIS_X), (p.plate_inertia_y, AXIS_Y))
    ):
        a[i_pos, i_vel] = 1.0
        a[i_ang, i_rate] = 1.0
        if simplified:
            # Eq. 22: thdd = K dp / J_p; xdd = 5/7 (r thdd - g th).
            a[i_rate, i_dp] = p.torque_gain / inertia
            a[i_vel, i_ang] = -5.0 / 7.0 * g
            a[i_vel, i_dp] = 5.0 / 7.0 * r * p.torque_gain / inertia
        else:
            m = np.array([[mb + p.ball_inertia / r**2, -mb * r], [-mb * r, inertia + mb * r**2]])
            # Right-hand side, linear in (pos, ang, dp): f1 = -mb g ang; f2 = K dp - mb g (pos - r ang).
            rhs = np.array([[0.0, -mb * g, 0.0], [-mb * g, mb * g * r, p.torque_gain]])
            acc = np.linalg.solve(m, rhs)
            for row, i_out in ((0, i_vel), (1, i_rate)):
                a[i_out, i_pos], a[i_out, i_ang], a[i_out, i_dp] = acc[row]
        a[i_dp, i_dp] = -1.0 / p.valve_time_constant
        b[i_dp, k] = p.valve_gain / p.valve_time_constant
    return a, b


def numerical_jacobian(p: PlantParams, step: float = 1e-6) -> tuple[np.ndarray, np.ndarray]:
    """Central-difference (A, B) of :func:`derivatives` at the equilibrium (check only)."""
    x0 = np.zeros(STATE_SIZE)
    u0 = np.full(2, p.valve_neutral_voltage)
    scale = np.array([1e-3, 1e-3, 1e-3, 1e-3, 1e-3, 1e-3, 1e-3, 1e-3, 1e2, 1e2])
    a = np.empty((STATE_SIZE, STATE_SIZE))
    for j in range(STATE_SIZE):
        h = np.zeros(STATE_SIZE)
        h[j] = step * scale[j]
        a[:, j] = (derivatives(x0 + h, u0, p) - derivatives(x0 - h, u0, p)) / (2 * h[j])
    b = np.empty((STATE_SIZE, 2))
    for j in range(2):
        h = np.zeros(2)
        h[j] = step
        b[:, j] = (derivatives(x0, u0 + h, p) - derivatives(x0, u0 - h, p)) / (2 * step)
    return a, b
