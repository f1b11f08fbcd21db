"""Discrete LQR design on the linearized plant, with Q and R from Bryson's rule.

No ROS here. The controller node calls :func:`design_lqr` at start-up and again
whenever a weight or the rate changes (``ros2 param set``); a ValueError leaves the
running gains untouched and its message is the reason given to the user.
"""

from __future__ import annotations

from dataclasses import dataclass

import control
import numpy as np
from pamplate_runtime.config import documented
from pamplate_sim.plant import STATE_SIZE, PlantParams, linear_model
from scipy.linalg import matrix_balance

INPUT_SIZE = 2


@dataclass(frozen=True)
class BrysonLimits:
    """Largest acceptable deviation of each state and of the valve voltage (paper Eq. 24)."""

    position: float = documented("m", "largest ball position error (both axes); Q = 1/max^2")
    velocity: float = documented("m/s", "largest ball velocity error")
    angle: float = documented("rad", "largest plate angle")
    angular_rate: float = documented("rad/s", "largest plate angular rate")
    pressure_difference: float = documented("Pa", "largest muscle-pair pressure difference")
    voltage: float = documented("V", "largest valve voltage off neutral; R = 1/max^2")

    def __post_init__(self) -> None:
        for name, value in vars(self).items():
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"bryson.{name} must be a positive number, got {value}")

    def state_limits(self) -> np.ndarray:
        """The limits in state order (both axes alike)."""
        per_axis = (self.position, self.velocity, self.angle, self.angular_rate)
        return np.array([*per_axis[:2], *per_axis[:2], *per_axis[2:], *per_axis[2:], *(self.pressure_difference,) * 2])


def bryson_weights(limits: BrysonLimits) -> tuple[np.ndarray, np.ndarray]:
    """Q_ii = 1 / max(x_i)^2 and R_jj = 1 / max(u_j)^2 (paper Eq. 24)."""
    q = np.diag(1.0 / limits.state_limits() ** 2)
    r = np.eye(INPUT_SIZE) / limits.voltage**2
    return q, r


def weight_matrix(values, size: int, name: str) -> np.ndarray:
    """A weight given as ``size`` diagonal entries or ``size**2`` row-major entries."""
    flat = np.asarray(values, dtype=float).ravel()
    if flat.size == size:
        return np.diag(flat)
    if flat.size == size * size:
        return flat.reshape(size, size)
    raise ValueError(f"{name} needs {size} diagonal or {size * size} row-major values, got {flat.size}")


def validate_weights(q: np.ndarray, r: np.ndarray) -> None:
    """Q symmetric positive semidefinite, R symmetric positive definite, else ValueError."""
    for name, m, size in (("Q", q, STATE_SIZE), ("R", r, INPUT_SIZE)):
        if m.shape != (size, size):
            raise ValueError(f"{name} must be {size}x{size}, got {m.shape}")
        if not np.all(np.isfinite(m)):
            raise ValueError(f"{name} has a non-finite entry")
        if not np.allclose(m, m.T, rtol=1e-9, atol=0.0):
            raise ValueError(f"{name} must be symmetric")
    q_min = np.linalg.eigvalsh(q).min()
    if q_min < -1e-12 * max(1.0, np.abs(q).max()):
        raise ValueError(f"Q must be positive semidefinite (smallest eigenvalue {q_min:.3g})")
    r_min = np.linalg.eigvalsh(r).min()
    if r_min <= 0:
        raise ValueError(f"R must be positive definite (smallest eigenvalue {r_min:.3g})")


def unstabilizable_modes(ad: np.ndarray, bd: np.ndarray, tol: float = 1e-9) -> list[complex]:
    """Eigenvalues on or outside the unit circle that the input cannot move (PBH test).

    Done on a balanced realization: the states' units span ten decades (m and Pa).
    """
    balanced, transform = matrix_balance(ad, permute=False)
    bd = np.linalg.solve(transform, bd)
    ad = balanced
    bd = bd / np.maximum(np.linalg.norm(bd, axis=0), 1e-300)
    bad = []
    for lam in np.linalg.eigvals(ad):
        if abs(lam) < 1.0:
            continue
        pencil = np.hstack([lam * np.eye(ad.shape[0]) - ad, bd])
        singular = np.linalg.svd(pencil, compute_uv=False)
        if singular[-1] <= tol * max(1.0, singular[0]):
            bad.append(complex(lam))
    return bad


def discretize(a: np.ndarray, b: np.ndarray, period: float) -> tuple[np.ndarray, np.ndarray]:
    """Zero-order-hold discretization: the valve command is held for one period."""
    sampled = control.c2d(control.ss(a, b, np.eye(a.shape[0]), 0.0), period, method="zoh")
    return np.asarray(sampled.A), np.asarray(sampled.B)


@dataclass(frozen=True)
class LqrDesign:
    period: float  # [s] control period the gain is designed for
    a: np.ndarray  # continuous (10, 10)
    b: np.ndarray  # continuous (10, 2), input in volts off neutral
    ad: np.ndarray  # discrete (10, 10)
    bd: np.ndarray  # discrete (10, 2)
    q: np.ndarray
    r: np.ndarray
    gain: np.ndarray  # K (2, 10): u = -K x
    closed_loop_poles: np.ndarray  # eigenvalues of ad - bd K


def design_lqr(params: PlantParams, period: float, q: np.ndarray, r: np.ndarray) -> LqrDesign:
    """Validate the weights and the model, then the discrete LQR gain at ``period``.

    The model is the exact linearization (``linear_model(params)``), not the paper's
    Eq. 22: it keeps the ball's weight torque on the plate, which is what makes the
    plate axis open-loop unstable (poles near +-3.5 rad/s).
    """
    validate_weights(q, r)
    return design_on_model(*linear_model(params), period, q, r)


def design_on_model(a: np.ndarray, b: np.ndarray, period: float, q: np.ndarray, r: np.ndarray) -> LqrDesign:
    """The discrete LQR gain of the continuous model (a, b) at ``period``, else ValueError."""
    if not (np.isfinite(period) and period > 0):
        raise ValueError(f"control period must be positive, got {period}")
    ad, bd = discretize(a, b, period)
    bad = unstabilizable_modes(ad, bd)
    if bad:
        raise ValueError(f"(A, B) is not stabilizable: modes {bad} cannot be moved by the valves")
    try:
        gain, _, poles = control.dlqr(ad, bd, q, r)
    except (ValueError, np.linalg.LinAlgError) as error:
        raise ValueError(f"the Riccati equation has no stabilizing solution for these weights: {error}") from None
    poles = np.asarray(poles)
    if not np.all(np.abs(poles) < 1.0):
        raise ValueError(f"the design is not stable (closed-loop |z| max {np.abs(poles).max():.4f})")
    return LqrDesign(period, a, b, ad, bd, q, r, np.asarray(gain), poles)


#: The plate's states (angles, rates, pressure differences): the plate-angle loop's.
PLATE_STATES = (4, 5, 6, 7, 8, 9)


def plate_model(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(A, B) with the ball's rows and columns zeroed: the plate sub-model in the full state
    order, for a plate without a ball (the ball states stay where they are)."""
    ball = [i for i in range(STATE_SIZE) if i not in PLATE_STATES]
    a, b = a.copy(), b.copy()
    a[ball], a[:, ball], b[ball] = 0.0, 0.0, 0.0
    return a, b


def design_plate_lqr(params: PlantParams, period: float, q: np.ndarray, r: np.ndarray) -> LqrDesign:
    """The plate-angle loop (no ball on the plate): dlqr on the plate sub-model of
    ``linear_model(params)`` with Q's plate block, the gain 0 on the ball states. Its (a, b)
    are :func:`plate_model`'s, the model the estimator runs on without a ball."""
    validate_weights(q, r)
    a, b = plate_model(*linear_model(params))
    keep = list(PLATE_STATES)
    plate = design_on_model(a[np.ix_(keep, keep)], b[keep], period, q[np.ix_(keep, keep)], r)
    gain = np.zeros((INPUT_SIZE, STATE_SIZE))
    gain[:, keep] = plate.gain
    return LqrDesign(period, a, b, *discretize(a, b, period), q, r, gain, plate.closed_loop_poles)
