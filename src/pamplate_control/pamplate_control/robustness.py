"""Linear robustness analysis of the whole controller: plant, command delay, Kalman
filter (with its disturbance states), predictor and law, in one closed-loop matrix.

No ROS here. :func:`closed_loop_matrix` builds the discrete closed loop at the control
period of a loop from :func:`pamplate_control.config.build_loop`: the true plant is the
design model with its input gain (``K_v``, the loop gain ``K K_v``) scaled by
``gain_factor``, every sensor (touchscreen, gyro, accelerometer) sampled each period at
the period's instant, the command acting ``delay`` after its period (a whole number of
periods), the stationary filter of ``KalmanEstimator.steady_state`` driven by the
commands acting, the predictor of ``ControlLoop`` over the commands in flight, the
compensation of the learnt disturbances and the LQR gain. Its spectral radius below 1
means the linear loop is stable; docs/control.md ("Robustness") uses it over the gain
range.
"""

from __future__ import annotations

import numpy as np
from pamplate_sim.plant import STATE_SIZE

from pamplate_control.control_loop import ControlLoop
from pamplate_control.estimator import TIME_QUANTUM

#: The filter's measurements, all sampled each period.
SENSORS = ("touch_x", "touch_y", "gyro_x", "gyro_y", "accel_x", "accel_y")


def closed_loop_matrix(loop: ControlLoop, delay: float, gain_factor: float = 1.0) -> np.ndarray:
    """The closed loop's transition matrix on (plant, past commands, filter state): the plant's
    commands act ``delay`` [s] after their period, the loop designs for ``loop.delays.command``."""
    design, estimator, period = loop.design, loop.estimator, loop.design.period
    actual, designed = (_periods(d, period) for d in (delay, loop.delays.command))
    n, m, f = STATE_SIZE, design.bd.shape[1], estimator.size
    scale = estimator._scale
    phi_s, gamma_s, _ = estimator._transition(round(period / TIME_QUANTUM))
    phi, gamma = phi_s * scale[:, None] / scale[None, :], gamma_s * scale[:, None]
    prior_p = estimator.steady_state(period, SENSORS)[1]
    c_filter = np.array([estimator.rows[name].c for name in SENSORS])
    noise = np.diag([estimator.rows[name].std**2 for name in SENSORS])
    # the measurement update's gain P C' (C P C' + R)^-1 (dlqe's L is Phi times it)
    gain_l = np.linalg.solve(c_filter @ prior_p @ c_filter.T + noise, c_filter @ prior_p).T
    c_plant = c_filter[:, :n]  # the true plant has no gyro bias and no disturbances
    # State (x, u_{k-1} ... u_{k-H}, x_hat), H the longer delay (at least 1).
    held = max(actual, designed, 1)
    size = n + m * held + f
    x_hat = slice(n + m * held, size)

    def command(j: int) -> np.ndarray:
        """Rows giving u_{k-j} (j >= 1: the history; j = 0: the law's, below)."""
        return law if j == 0 else np.eye(size)[n + m * (j - 1):n + m * j]

    # u_k = -K (predicted - x_ref) + u_ff: predicted = Phi^D x_hat + sum_j Phi^(j-1) Gamma u_{k-j}
    # over the D commands in flight (j = 1..D), x_ref and u_ff the compensation of the disturbances.
    target = estimator._target
    shift = np.zeros((n + m, f))
    shift[:, f - target.shape[1]:] = target
    k = design.gain
    law = np.zeros((m, size))
    law[:, x_hat] = -k @ (np.linalg.matrix_power(phi, designed)[:n] - shift[:n]) + shift[n:]
    for j in range(1, designed + 1):
        law += -k @ (np.linalg.matrix_power(phi, j - 1) @ gamma)[:n] @ command(j)
    a = np.zeros((size, size))
    a[:n, :n] = design.ad
    a[:n] += gain_factor * design.bd @ command(actual)
    a[n:n + m] = law
    a[n + m:n + m * held, n:n + m * (held - 1)] = np.eye(m * (held - 1))
    prior = gamma @ command(designed)
    prior[:, x_hat] += phi
    # x_hat+ = prior + L (C x+ - C_f prior)
    a[x_hat] = prior - gain_l @ c_filter @ prior + gain_l @ c_plant @ a[:n]
    return a


def _periods(delay: float, period: float) -> int:
    steps = round(delay / period)
    if not np.isclose(steps * period, delay, atol=1e-9):
        raise ValueError(f"delay {delay} s is not a whole number of {period} s periods")
    return steps


def spectral_radius(loop: ControlLoop, delay: float, gain_factor: float = 1.0) -> float:
    """Largest |eigenvalue| of :func:`closed_loop_matrix`: below 1, the linear loop is stable."""
    return float(np.abs(np.linalg.eigvals(closed_loop_matrix(loop, delay, gain_factor))).max())
