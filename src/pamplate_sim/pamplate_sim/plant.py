"""Nonlinear model of the PAM-actuated ball-and-plate rig, and its linearization.

No ROS here: the simulator node, the controller design, the batch API and the
benchmarks all call these functions. The derivation, and every place where it
departs from the paper's printed equations, is in ``docs/model.md``; in short:

* The plate is two decoupled ball-and-beam systems (paper Sec. 3). Axis x has the
  ball position ``x`` and the plate angle ``theta_x`` (paper q1, q3) with the plate
  inertia ``m_p w^2 / 12``; axis y has ``y``, ``theta_y`` (q2, q4) and
  ``m_p l^2 / 12``. A positive angle raises the + edge, so the ball rolls to -x.
* Per axis, from the Lagrangian of Eqs. 1-16, with the ball's absolute spin
  ``xdot / r - thdot`` (rolling without slip on a turning plate; the paper's Eq. 9
  drops ``thdot``), ``m_e = m_b + J_b/r^2`` and ``c = m_b r + J_b/r``::

    m_e xdd - c thdd - m_b x thd^2 + m_b g sin(th) = 0
    (J_p + J_b + m_b r^2 + m_b x^2) thdd - c xdd + 2 m_b x xd thd
        + m_b g (x cos(th) - r sin(th)) = T

  The paper's Eq. 17 prints ``m_b r q3_dot`` where the Lagrangian gives the angular
  acceleration, and uses ``w`` for both axes' inertia (Eq. 5 has ``l`` for axis 2).
* Muscle torque ``T = K dp`` (Eq. 18) with ``dp = p_A - p_B`` of the antagonistic
  pair and ``K = (pi/4) L D0^2 [3 (1-eps0)^2 / tan^2(alpha0) - 1/sin^2(alpha0)]``:
  the Tondu-Lopez static force of one muscle times the lever arm. The paper's Eq. 19
  has tan^2 and sin^2 in the numerators (a muscle force ~30x too small for a
  DMSP-10) and pi/2, which counts dp as each muscle's deviation (half p_A - p_B).
  Less ``k_theta theta`` (``muscle_stiffness_x``, ``_y``, not in the paper): the tilt
  lengthens one muscle and shortens the other, so each pair is a spring of its own
  (docs/model.md, section 3).
* Valve and muscle pressure: first-order lag (Eq. 20),
  ``tau_v dp_dot + dp = K_v (u - u_neutral)``, with u clipped to the valve's input
  range and |dp| held within the supply pressure.

All functions broadcast over leading axes: a state of shape (..., 10) with a
control of shape (..., 2) and parameters whose fields are floats or arrays of the
leading shape, which is what the batch simulator uses.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, fields, replace
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from pamplate_sim.effects import held_at_limit, hysteresis_rate, muscle_torque, per_axis, valve_rate, valve_target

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
#: The muscle pairs' springs, beam x's and beam y's (each pair at its own pressure and length).
SPRINGS = ("muscle_stiffness_x", "muscle_stiffness_y")
#: The valves' gains, beam x's and beam y's (an identified one also holds its beam's inertia error).
VALVE_GAINS = ("valve_gain_x", "valve_gain_y")


def _doc(unit: str, description: str) -> dict[str, str]:
    """Field metadata: the unit and description that ROS parameter descriptors show."""
    return {"unit": unit, "description": description}


@dataclass(frozen=True)
class PlantParams:
    """Physical parameters; field names are the keys under ``plant:`` in the YAML."""

    ball_mass: float = field(metadata=_doc("kg", "m_b, mass of the (solid steel) ball"))
    ball_radius: float = field(metadata=_doc("m", "r, radius of the ball"))
    plate_mass: float = field(metadata=_doc("kg", "m_p, mass of the plate (with touchscreen and frame)"))
    plate_width: float = field(metadata=_doc("m", "w, plate size along x (beam x: J_p = m_p w^2/12)"))
    plate_length: float = field(metadata=_doc("m", "l, plate size along y (beam y: J_p = m_p l^2/12)"))
    gravity: float = field(metadata=_doc("m/s^2", "g, acceleration due to gravity"))
    muscle_diameter: float = field(metadata=_doc("m", "D_0, nominal inner diameter of a muscle"))
    braid_angle: float = field(metadata=_doc("rad", "alpha_0, initial braid angle of the muscle, below pi/2"))
    initial_contraction: float = field(metadata=_doc("-", "epsilon_0, initial contraction ratio, below 1"))
    lever_arm: float = field(metadata=_doc("m", "L, distance from the plate's pivot to the muscle attachment"))
    valve_gain_x: float = field(
        metadata=_doc("Pa/V", "K_v of beam x's valve, steady-state pressure difference per volt off neutral")
    )
    valve_gain_y: float = field(metadata=_doc("Pa/V", "K_v of beam y's valve"))
    valve_time_constant: float = field(metadata=_doc("s", "tau_v, time constant of the valve-muscle pressure lag"))
    valve_neutral_voltage: float = field(metadata=_doc("V", "valve input with the spool centred"))
    valve_min_voltage: float = field(metadata=_doc("V", "lowest valve input; lower commands are clipped"))
    valve_max_voltage: float = field(metadata=_doc("V", "highest valve input; higher commands are clipped"))
    pressure_difference_limit: float = field(metadata=_doc("Pa", "largest |p_A - p_B| (supply pressure)"))
    muscle_stiffness_x: float = field(
        metadata=_doc("N m/rad", "k_theta of beam x's muscle pair: torque -k_theta theta (Tondu-Lopez, >= 0)")
    )
    muscle_stiffness_y: float = field(metadata=_doc("N m/rad", "k_theta of beam y's muscle pair (>= 0)"))

    def __post_init__(self) -> None:
        for f in fields(self):
            value = np.asarray(getattr(self, f.name), dtype=float)
            if not np.all(np.isfinite(value)):
                raise ValueError(f"plant.{f.name} must be finite, got {value}")
            if f.name in SPRINGS:
                if np.any(value < 0):
                    raise ValueError(f"plant.{f.name} must be >= 0, got {value}")
            elif f.name not in ("valve_min_voltage", "valve_neutral_voltage") and np.any(value <= 0):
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

    # Derived quantities (cached: the batch simulator evaluates them every step) -------

    @cached_property
    def ball_inertia(self) -> float:
        """J_b = 2/5 m_b r^2 [kg m^2], solid sphere."""
        return 0.4 * self.ball_mass * self.ball_radius**2

    @cached_property
    def ball_effective_mass(self) -> float:
        """m_b + J_b / r^2 [kg]: the ball's inertia to rolling along the plate."""
        return self.ball_mass + self.ball_inertia / self.ball_radius**2

    @cached_property
    def ball_coupling(self) -> float:
        """m_b r + J_b / r [kg m]: ball-plate coupling of the accelerations."""
        return self.ball_mass * self.ball_radius + self.ball_inertia / self.ball_radius

    @cached_property
    def plate_inertia_x(self) -> float:
        """Plate inertia of beam x (about the axis that tilts it along x) [kg m^2]."""
        return self.plate_mass * self.plate_width**2 / 12.0

    @cached_property
    def plate_inertia_y(self) -> float:
        """Plate inertia of beam y [kg m^2]."""
        return self.plate_mass * self.plate_length**2 / 12.0

    @cached_property
    def muscle_force_factor(self) -> float:
        """3 (1-eps0)^2 / tan^2(alpha0) - 1 / sin^2(alpha0) [-] (Tondu-Lopez)."""
        a0 = np.asarray(self.braid_angle)
        return 3.0 * (1.0 - self.initial_contraction) ** 2 / np.tan(a0) ** 2 - 1.0 / np.sin(a0) ** 2

    @cached_property
    def torque_gain(self) -> float:
        """K in T = K (p_A - p_B) [N m / Pa], the same for both pairs."""
        return math.pi / 4.0 * self.lever_arm * self.muscle_diameter**2 * self.muscle_force_factor

    @property
    def springs(self) -> tuple[float, float]:
        """(k_theta of beam x, of beam y) [N m/rad]."""
        return self.muscle_stiffness_x, self.muscle_stiffness_y

    def with_springs(self, x: float, y: float | None = None) -> PlantParams:
        """These parameters with beam x's spring ``x`` and beam y's ``y`` (default: ``x`` too) [N m/rad]."""
        return replace(self, muscle_stiffness_x=x, muscle_stiffness_y=x if y is None else y)

    @property
    def valve_gains(self) -> tuple[float, float]:
        """(K_v of beam x's valve, of beam y's) [Pa/V]."""
        return self.valve_gain_x, self.valve_gain_y

    def with_valve_gains(self, x: float, y: float | None = None) -> PlantParams:
        """These parameters with beam x's valve gain ``x`` and beam y's ``y`` (default: ``x`` too) [Pa/V]."""
        return replace(self, valve_gain_x=x, valve_gain_y=x if y is None else y)

    @property
    def voltage_span(self) -> tuple[float, float]:
        """Largest valve-voltage excursion below and above neutral [V]."""
        return (
            self.valve_neutral_voltage - self.valve_min_voltage,
            self.valve_max_voltage - self.valve_neutral_voltage,
        )

    @property
    def size(self) -> int | None:
        """Number of plants when the fields are arrays (batch), None for one plant."""
        shape = np.shape(self.ball_mass)
        return shape[0] if shape else None

    def stacked(self, others: Sequence[PlantParams]) -> PlantParams:
        """Parameters of ``[self, *others]`` as arrays, for the batch simulator."""
        return stack_params([self, *others])


def stack_params(every: Sequence[PlantParams]) -> PlantParams:
    """One PlantParams whose fields are arrays over ``every`` (validated as a whole)."""
    if not every:
        raise ValueError("need at least one PlantParams to stack")
    return PlantParams(**{f.name: np.array([getattr(p, f.name) for p in every]) for f in fields(PlantParams)})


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


@dataclass(frozen=True)
class _Constants:
    """Parameters as arrays for the axis-first layout of :func:`derivatives_axis_first` (see _constants)."""

    ball_mass: np.ndarray
    ball_radius: np.ndarray
    ball_weight: np.ndarray  # m_b g
    m11: np.ndarray  # m_e
    m12: np.ndarray  # -c
    m22_centred: np.ndarray  # (J_px, J_py) + J_b + m_b r^2, shape (2, *param_shape)
    torque_gain: np.ndarray
    stiffness: np.ndarray  # [N m/rad] (muscle_stiffness_x, _y), shape (2, *param_shape)
    pressure_limit: np.ndarray
    valve_gain: np.ndarray  # [Pa/V] (valve_gain_x, _y), shape (2, *param_shape)
    valve_time_constant: np.ndarray
    valve_neutral: np.ndarray
    valve_min: np.ndarray
    valve_max: np.ndarray


def _constants(p: PlantParams, ball: bool = True) -> _Constants:
    """Constants of ``p``, computed once per PlantParams (the batch hot path). ``ball=False``:
    no ball on the plate, its mass 0 (the ball states then stay where they are)."""
    key = "_constants" if ball else "_constants_no_ball"
    cached = p.__dict__.get(key)
    if cached is None:
        mb, r = np.asarray(p.ball_mass, dtype=float) * ball, np.asarray(p.ball_radius, dtype=float)
        inertia = np.stack([np.asarray(p.plate_inertia_x), np.asarray(p.plate_inertia_y)])
        cached = _Constants(
            ball_mass=mb,
            ball_radius=r,
            ball_weight=mb * p.gravity,
            # without a ball m11 = 1 only keeps the mass matrix regular: f1 = 0 gives xdd = 0
            m11=np.asarray(p.ball_effective_mass) if ball else np.ones_like(mb),
            m12=-np.asarray(p.ball_coupling) * ball,
            m22_centred=inertia + (p.ball_inertia + mb * r**2) * ball,
            torque_gain=np.asarray(p.torque_gain),
            stiffness=np.asarray(p.springs, dtype=float),
            pressure_limit=np.asarray(p.pressure_difference_limit, dtype=float),
            valve_gain=np.asarray(p.valve_gains, dtype=float),
            valve_time_constant=np.asarray(p.valve_time_constant, dtype=float),
            valve_neutral=np.asarray(p.valve_neutral_voltage, dtype=float),
            valve_min=np.asarray(p.valve_min_voltage, dtype=float),
            valve_max=np.asarray(p.valve_max_voltage, dtype=float),
        )
        p.__dict__[key] = cached  # frozen dataclass: cache the way cached_property does
    return cached


def clip_voltage(u: np.ndarray, params: PlantParams) -> np.ndarray:
    """Valve input voltages (..., 2) clipped to the valve's range [V]."""
    c = _constants(params)
    return np.moveaxis(np.clip(np.moveaxis(np.asarray(u, dtype=float), -1, 0), c.valve_min, c.valve_max), 0, -1)


def _pressure_rate(dp: np.ndarray, u: np.ndarray, c: _Constants) -> np.ndarray:
    """d(dp)/dt, axis first: dp and u of shape (2, ...)."""
    # minimum/maximum, not np.clip: the same result at a fraction of the call overhead.
    u = np.minimum(np.maximum(u, c.valve_min), c.valve_max)
    rate = (per_axis(c.valve_gain, u.ndim) * (u - c.valve_neutral) - dp) / c.valve_time_constant
    return held_at_limit(dp, rate, c.pressure_limit)


def _axis_first(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Broadcast the leading shapes of ``a`` (..., n) and ``b`` (..., m), then move the last axis first."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    lead = np.broadcast_shapes(a.shape[:-1], b.shape[:-1])
    a, b = np.broadcast_to(a, lead + a.shape[-1:]), np.broadcast_to(b, lead + b.shape[-1:])
    return np.moveaxis(a, -1, 0), np.moveaxis(b, -1, 0)


def pressure_rate(dp: np.ndarray, u: np.ndarray, p: PlantParams) -> np.ndarray:
    """d(dp)/dt (..., 2) of the valve lag, stopped at the pressure-difference limit [Pa/s]."""
    return np.moveaxis(_pressure_rate(*_axis_first(dp, u), _constants(p)), 0, -1)


def derivatives_axis_first(
    s: np.ndarray, u: np.ndarray, p: PlantParams, effects=None, target=None, ball: bool = True
) -> np.ndarray:
    """State derivative in the axis-first layout: ``s`` (10, ...), ``u`` (2, ...), the
    same trailing shape (:func:`derivatives` broadcasts them).

    Both axes at once: ``s[0:4:2]`` is (x, y), ``s[1:4:2]`` their rates, ``s[4:8:2]``
    (theta_x, theta_y), ``s[5:8:2]`` their rates, ``s[8:10]`` (dp_x, dp_y). With
    ``s`` C-contiguous every operand is contiguous, which is what makes N plants fast.
    ``effects`` (:class:`pamplate_sim.effects.EffectTerms`, batch layout (.., N)) adds
    the effects beyond the design model; with hysteresis ``s[10:12]`` are its states.
    ``target``: their valve's :func:`pamplate_sim.effects.valve_target` of ``u``, when the
    caller holds ``u`` over many calls (the batch simulator's RK4 stages); else computed here.
    ``ball=False``: no ball on the plate (:func:`_constants`), the plate alone.
    """
    c = _constants(p, ball)
    pos, vel, ang, rate, dp = s[0:4:2], s[1:4:2], s[4:8:2], s[5:8:2], s[8:10]
    m22_centred = per_axis(c.m22_centred, pos.ndim)
    held_dp = np.minimum(np.maximum(dp, -c.pressure_limit), c.pressure_limit)
    if effects is None:
        torque, tilt = c.torque_gain * held_dp - per_axis(c.stiffness, ang.ndim) * ang, ang
    else:
        z = s[10:12] if effects.hysteretic else None
        torque, tilt = muscle_torque(ang, held_dp, z, c.torque_gain, effects), ang + effects.level
    sin_ang = np.sin(tilt)
    mb_pos = c.ball_mass * pos
    # Each axis's 2x2 mass matrix [[m11, m12], [m12, m22]] [xdd, thdd] = [f1, f2], solved.
    m22 = m22_centred + mb_pos * pos
    f1 = mb_pos * rate**2 - c.ball_weight * sin_ang
    f2 = torque - 2.0 * mb_pos * vel * rate - c.ball_weight * (pos * np.cos(tilt) - c.ball_radius * sin_ang)
    det = c.m11 * m22 - c.m12 * c.m12
    out = np.empty(s.shape)
    out[0:4:2] = vel
    out[1:4:2] = (m22 * f1 - c.m12 * f2) / det
    out[4:8:2] = rate
    out[5:8:2] = (c.m11 * f2 - c.m12 * f1) / det
    if effects is None:
        out[8:10] = _pressure_rate(dp, u, c)
    else:
        out[8:10] = valve_rate(dp, valve_target(u, c, effects) if target is None else target, c, effects)
        if effects.hysteretic:
            out[10:12] = hysteresis_rate(s[10:12], out[8:10], effects)
    return out


def derivatives(state: np.ndarray, u: np.ndarray, p: PlantParams) -> np.ndarray:
    """Time derivative (..., 10) of the nonlinear state; ``u`` (..., 2) are the valve voltages [V]."""
    return np.moveaxis(derivatives_axis_first(*_axis_first(state, u), p), 0, -1)


def total_energy(state: np.ndarray, p: PlantParams) -> np.ndarray:
    """Kinetic plus potential energy of plate and ball [J] (Eqs. 5, 7, 15, ball spin corrected)."""
    s = np.asarray(state, dtype=float)
    mb, r, g = p.ball_mass, p.ball_radius, p.gravity
    energy = 0.0
    for inertia, spring, (i_pos, i_vel, i_ang, i_rate, _) in zip(
        (p.plate_inertia_x, p.plate_inertia_y), p.springs, (AXIS_X, AXIS_Y), strict=True
    ):
        pos, vel, ang, rate = s[..., i_pos], s[..., i_vel], s[..., i_ang], s[..., i_rate]
        plate = 0.5 * inertia * rate**2
        ball_translation = 0.5 * mb * (vel**2 - 2.0 * r * vel * rate + (r**2 + pos**2) * rate**2)
        ball_spin = 0.5 * p.ball_inertia * (vel / r - rate) ** 2
        potential = mb * g * (pos * np.sin(ang) + r * np.cos(ang)) + 0.5 * spring * ang**2
        energy = energy + plate + ball_translation + ball_spin + potential
    return energy


def ball_on_plate(state: np.ndarray, p: PlantParams) -> np.ndarray:
    """True while the ball's centre is over the plate (|x| <= w/2, |y| <= l/2)."""
    s = np.asarray(state, dtype=float)
    return (np.abs(s[..., 0]) <= p.plate_width / 2) & (np.abs(s[..., 2]) <= p.plate_length / 2)


def linear_model(p: PlantParams, simplified: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Continuous-time (A, B) at the level, centred equilibrium.

    Input is the valve voltage off neutral [V]. ``simplified=True`` is the paper's
    Eq. 22 (ball dynamics neglected in the plate equation, m_b << m_p, and its ``p_3``
    read as ``q_3``) with the ball-spin correction: ``xdd = r thdd - 5/7 g th``, where
    the paper's Eq. 9 gives ``5/7 r thdd``. The default solves the full linearized
    Eq. 21 (its third line should read ``- m_b r q1_ddot``; the spin correction adds
    ``J_b``), which is the exact Jacobian of :func:`derivatives`.
    """
    mb, r, g = p.ball_mass, p.ball_radius, p.gravity
    a = np.zeros((STATE_SIZE, STATE_SIZE))
    b = np.zeros((STATE_SIZE, 2))
    for k, (inertia, spring, valve_gain, (i_pos, i_vel, i_ang, i_rate, i_dp)) in enumerate(
        zip((p.plate_inertia_x, p.plate_inertia_y), p.springs, p.valve_gains, (AXIS_X, AXIS_Y), strict=True)
    ):
        a[i_pos, i_vel] = 1.0
        a[i_ang, i_rate] = 1.0
        if simplified:
            # thdd = K dp / J_p; the ball equation divided by m_e = 7/5 m_b.
            a[i_rate, i_dp] = p.torque_gain / inertia
            a[i_vel, i_ang] = -mb * g / p.ball_effective_mass
            a[i_vel, i_dp] = p.ball_coupling / p.ball_effective_mass * p.torque_gain / inertia
        else:
            m = np.array(
                [
                    [p.ball_effective_mass, -p.ball_coupling],
                    [-p.ball_coupling, inertia + p.ball_inertia + mb * r**2],
                ]
            )
            # Right-hand side, linear in (pos, ang, dp): f1 = -mb g ang; f2 = K dp - k ang - mb g (pos - r ang).
            rhs = np.array([[0.0, -mb * g, 0.0], [-mb * g, mb * g * r - spring, p.torque_gain]])
            acc = np.linalg.solve(m, rhs)
            for row, i_out in ((0, i_vel), (1, i_rate)):
                a[i_out, i_pos], a[i_out, i_ang], a[i_out, i_dp] = acc[row]
        a[i_dp, i_dp] = -1.0 / p.valve_time_constant
        b[i_dp, k] = valve_gain / p.valve_time_constant
    return a, b


def level_offset_columns(p: PlantParams) -> np.ndarray:
    """(10, 2): what a level offset of each axis does in :func:`linear_model` (per rad).
    Gravity sees it as plate angle (the ball rolls, its weight's lever changes), the
    muscles' spring does not: it acts on the angle between plate and frame."""
    return linear_model(p.with_springs(0.0))[0][:, [AXIS_X[2], AXIS_Y[2]]]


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
