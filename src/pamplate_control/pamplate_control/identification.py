"""Plant identification from a recorded experiment (no ROS): valve commands, IMU, touchscreen.

Per axis (x: ``theta_x``, valve_x; y: ``theta_y``, valve_y), from the linear model of
docs/model.md with the ball's weight kept as a measured input:

* **Gyro**: ``w_m = k theta_dot + b`` (scale k, bias b). The accelerometer reads the angle,
  ``theta_acc = asin(a / g)``; regressing it on the integrated gyro,
  ``theta_acc = I / k - (b / k) t + c`` with ``I = int w_m dt`` (linear least squares;
  the noisy accelerometer is the dependent variable), gives k, b and the absolute angle
  ``theta = (I - b t - c') / k`` without the accelerometer's noise.
* **Plate**: ``theta_ddot = G q + c_x x + c_th theta + a_0`` with the valve lag
  ``tau_v q_dot + q = u(t - d) - u_0``: G = K K_v / J [rad/s^2/V] the loop gain, tau_v the
  valve time constant, d the delay from a command's stamp to its acting on the valve
  (transport, driver, valve electronics), c_x the ball's weight, c_th the tilt's own
  torque (the muscles' stiffness, ``-k_theta / J`` on the plate alone), a_0 a torque
  offset. Integrated over windows of ``window`` seconds, each with its own initial
  rate (which also takes the gyro bias): ``w_m / k = w_0 + G Q(t) + c_x X(t) + c_th Th(t)
  + a_0 t`` with ``Q = int q``, ``X = int x``, ``Th = int theta`` (theta from the gyro, so
  already through the IMU's low-pass). For given (tau_v, d) that is linear in the rest, so
  ``scipy.optimize.least_squares`` searches (tau_v, d) only (variable projection), with
  the linear parameters solved in each evaluation; q follows the exact solution of the lag
  between the commands (piecewise constant), so the cost is smooth in d. With a
  :class:`ValveModel`, the lag's input is the valve's opening through a dead band δ, and the
  torque ``G (q - h z)`` with z the muscles' Bouc-Wen state of width w along q: G h is one
  more linear coefficient, and δ and w are searched with (tau_v, d).
* **Ball** (with a ball): ``x_ddot = -a_r (theta + theta_0) + k_c theta_ddot`` with a_r the
  rolling gain (5/7 g for a solid ball), theta_0 the level offset (the ball rests where
  the sensors read -theta_0) and k_c = c / m_e (the ball radius for a solid ball).
  Integrated twice over windows, each with its own initial position and velocity:
  ``x = x_0 + v_0 t - a_r Th2(t) - a_r theta_0 t^2 / 2 + k_c theta(t)`` with
  ``Th2 = int int theta``: linear least squares.

Standard deviations come from the residuals (``s^2 (A^T A)^-1``, the Jacobian for the
nonlinear pair), with the sample count reduced by the residuals' lag-1 autocorrelation
(``n (1 - rho) / (1 + rho)``): they are a guide, not a guarantee (the model is linear,
the rig is not).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
import scipy.integrate
import scipy.optimize
import scipy.signal
from pamplate_sim.effects import valve_opening
from pamplate_sim.plant import PlantParams, linear_model

from pamplate_control.valve_compensation import ValveCompensation, bouc_wen_step

#: Axis -> (index of its valve, IMU gyro component and sign giving theta_dot, accelerometer component).
AXES = {"x": (0, 1, -1.0, 0), "y": (1, 0, 1.0, 1)}
#: [s] bounds of the valve time constant and of the delay searched.
TAU_BOUNDS = (2e-3, 0.5)
DELAY_BOUNDS = (0.0, 0.1)
#: [s] commands before the fits begin: the valve lag starts from rest at the first command.
SETTLE = 0.5
#: [rad] beyond this plate angle the linear model the fits assume is off (reference.yaml's limit).
LINEAR_ANGLE = 0.1
#: A gyro reading within this fraction of the gyro's full scale is taken as clipped: the driver's
#: rest-bias calibration moves the register's limit by its bias (MPU6050: up to ~1 %).
GYRO_CLIP_MARGIN = 0.01
#: Fraction of the command intervals that may be gaps (longer than 1.5 periods) before a warning.
MAX_LOST_COMMANDS = 0.01
#: Starting points of the (tau_v, d) search: the cost can have local minima in d.
STARTS = [(tau, d) for tau in (0.02, 0.05, 0.12) for d in (0.0, 0.01, 0.02, 0.035)]
#: With a dead band or hysteresis in the model (each evaluation costs several times more): the
#: delays', from two dead bands [V] (one start each left a 0.1 V dead band at -0.4 of the loop
#: gain, or 15 kPa of hysteresis at 0.56 on one axis: local minima).
NONLINEAR_STARTS = [(0.05, d, dead_band) for dead_band in (0.01, 0.05) for d in (0.0, 0.01, 0.02, 0.035)]


@dataclass(frozen=True)
class Recording:
    """An experiment's samples, times [s] on one clock (the header stamps)."""

    valve_t: np.ndarray  # (K,) command stamps
    valve: np.ndarray  # (K, 2) [V] valve_x, valve_y
    imu_t: np.ndarray  # (M,)
    gyro: np.ndarray  # (M, 3) [rad/s] angular_velocity x, y, z (REP-103)
    accel: np.ndarray  # (M, 3) [m/s^2]
    touch_t: np.ndarray = field(default_factory=lambda: np.zeros(0))  # (P,)
    touch: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))  # (P, 2) [m]
    touching: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))  # (P,)


@dataclass(frozen=True)
class Estimate:
    value: float
    std: float


@dataclass(frozen=True)
class Fit:
    """Measured and predicted samples of one fit, for the report's figures."""

    t: np.ndarray
    measured: np.ndarray
    predicted: np.ndarray
    unit: str

    @property
    def residual(self) -> np.ndarray:
        return self.measured - self.predicted

    @property
    def rms(self) -> float:
        return float(np.sqrt(np.mean(self.residual**2)))


@dataclass(frozen=True)
class AxisIdentification:
    axis: str
    estimates: dict[str, Estimate]  # name -> value, std (see UNITS)
    plate_fit: Fit  # plate rate [rad/s]
    ball_fit: Fit | None  # ball position [m]; None without a ball
    warnings: tuple[str, ...] = ()  # why the estimates may not hold
    peak_angle: float = 0.0  # [rad] the plate's largest angle over the fit (beyond LINEAR_ANGLE: a warning)
    gyro_clipped: int = 0  # samples of the fit at the gyro's full scale (any: a warning)

    @property
    def excitation_too_large(self) -> bool:
        """The plate left the linear range or the gyro clipped: repeat with a smaller excitation."""
        return self.peak_angle > LINEAR_ANGLE or self.gyro_clipped > 0


#: Estimate name -> unit.
UNITS = {
    "loop_gain": "rad/s^2/V",  # G = K K_v / J
    "valve_time_constant": "s",
    "delay": "s",  # command stamp to the command acting
    "dead_band": "V",  # half-width around neutral (ValveModel.dead_band)
    "hysteresis": "V",  # h = H / K_v, the loop's half-width in q (ValveModel.hysteresis)
    "hysteresis_width": "V",  # W / K_v
    "gyro_bias": "rad/s",  # of the IMU component the axis reads (angular_velocity.y for x, .x for y)
    "gyro_scale": "-",
    "ball_weight": "rad/s^2/m",  # c_x, the ball's weight on the plate
    "torque_offset": "rad/s^2",  # a_0
    "tilt_gain": "1/s^2",  # c_th = d theta_ddot / d theta (linear_model's A[5, 4], A[7, 6])
    "rolling_gain": "m/s^2/rad",  # a_r
    "level_offset": "rad",
    "rolling_lever": "m",  # k_c
}


def _effective_count(residual: np.ndarray) -> float:
    r = residual - residual.mean()
    rho = float(np.dot(r[1:], r[:-1]) / max(np.dot(r, r), 1e-300))
    rho = min(max(rho, 0.0), 0.99)
    return len(r) * (1 - rho) / (1 + rho)


def _covariance(jacobian: np.ndarray, residual: np.ndarray, free: int = 0) -> np.ndarray:
    """s^2 (J^T J)^-1, s^2 = RSS / (n - parameters - ``free``) (``free``: window offsets
    eliminated before), inflated by n / n_eff for correlated residuals."""
    n = len(residual)
    s2 = float(np.dot(residual, residual)) / max(n - jacobian.shape[1] - free, 1)
    return np.linalg.pinv(jacobian.T @ jacobian) * s2 * n / _effective_count(residual)


def _window_ids(t: np.ndarray, window: float) -> np.ndarray:
    return np.floor((t - t[0]) / window).astype(int)


def _demean(values: np.ndarray, ids: np.ndarray) -> np.ndarray:
    """Each column minus its mean within each window (the window offsets projected out)."""
    values = np.asarray(values, dtype=float)
    flat = values.reshape(len(ids), -1)
    counts = np.bincount(ids)
    out = np.empty_like(flat)
    for j in range(flat.shape[1]):
        means = np.bincount(ids, flat[:, j]) / np.maximum(counts, 1)
        out[:, j] = flat[:, j] - means[ids]
    return out.reshape(values.shape)


def _project_lines(values: np.ndarray, ids: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """Each column minus its least-squares line a + b tau within each window."""
    out = np.empty_like(values)
    for w in np.unique(ids):
        rows = ids == w
        basis = np.column_stack([np.ones(rows.sum()), tau[rows]])
        coef, *_ = np.linalg.lstsq(basis, values[rows], rcond=None)
        out[rows] = values[rows] - basis @ coef
    return out


def _lag_at_commands(acting: np.ndarray, u: np.ndarray, tau: float) -> tuple[np.ndarray, np.ndarray]:
    """q at each acting instant (0 at the first) and each interval's decay, exactly."""
    decay = np.exp(-np.diff(acting) / tau)
    q = [0.0]
    for a, target in zip(decay.tolist(), u.tolist(), strict=False):  # the lag's exact solution, command to command
        q.append(a * q[-1] + (1.0 - a) * target)
    return np.array(q), decay


def lag_integral(stamps: np.ndarray, u: np.ndarray, tau: float, delay: float, t: np.ndarray,
                 hysteresis_width: float | None = None) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
    """Q(t) = int q with tau q_dot + q = u(s - delay), u held from each stamp; q = 0 before the first.
    With ``hysteresis_width`` [V], (Q, Z): Z = int z, z the Bouc-Wen state of that width along q
    (:func:`hysteresis_path`), by Simpson's rule over each command's interval and its part up to t."""
    acting = stamps + delay
    h = np.diff(acting)
    q, decay = _lag_at_commands(acting, u, tau)
    big_q = np.concatenate([[0.0], np.cumsum(u[:-1] * h + (q[:-1] - u[:-1]) * tau * (1.0 - decay))])
    k = np.searchsorted(acting, t, side="right") - 1
    before = k < 0
    k = np.maximum(k, 0)
    s = np.maximum(t - acting[k], 0.0)
    value = np.where(before, 0.0, big_q[k] + u[k] * s + (q[k] - u[k]) * tau * (1.0 - np.exp(-s / tau)))
    if hysteresis_width is None:
        return value
    z = hysteresis_path(q, hysteresis_width)

    def z_integral(j, span):  # int z over [acting_j, acting_j + span], q moving monotonically towards u_j
        def z_at(offset):
            return bouc_wen_step(z[j], (q[j] - u[j]) * (np.exp(-offset / tau) - 1.0), hysteresis_width)

        return span / 6.0 * (z[j] + 4.0 * z_at(span / 2.0) + z_at(span))

    whole = np.arange(len(h))
    big_z = np.concatenate([[0.0], np.cumsum(z_integral(whole, h))])
    return value, np.where(before, 0.0, big_z[k] + z_integral(k, s))


def hysteresis_path(q: np.ndarray, width: float) -> np.ndarray:
    """Bouc-Wen z (from 0) at each sample of ``q``, which moves monotonically from one sample to
    the next (the lag between commands): bouc_wen_step over each monotone run at once."""
    step = np.diff(q)
    moving = np.flatnonzero(step)
    if not len(moving):
        return np.zeros(len(q))
    # a standstill belongs to the run it interrupts (or, before any move, to the first)
    last_move = np.maximum.accumulate(np.where(step != 0, np.arange(len(step)), moving[0]))
    direction = np.sign(step)[last_move]
    starts = np.concatenate([[0], np.flatnonzero(np.diff(direction)) + 1, [len(step)]])
    z = np.zeros(len(q))
    for a, b in zip(starts[:-1].tolist(), starts[1:].tolist(), strict=True):
        z[a + 1:b + 1] = bouc_wen_step(z[a], q[a + 1:b + 1] - q[a], width)
    return z


def _cumulative(t: np.ndarray, y: np.ndarray) -> np.ndarray:
    return scipy.integrate.cumulative_trapezoid(y, t, initial=0.0)


def _gyro_calibration(t, rate, accel_angle):
    """k, b, the absolute angle theta(t) and their standard deviations (see the module docstring)."""
    integral = _cumulative(t, rate)
    a = np.column_stack([integral, t - t[0], np.ones_like(t)])
    coef, *_ = np.linalg.lstsq(a, accel_angle, rcond=None)
    residual = accel_angle - a @ coef
    cov = _covariance(a, residual)
    alpha, beta, gamma = coef
    k, b = 1.0 / alpha, -beta / alpha
    # d(k)/d(alpha) = -1/alpha^2; d(b)/d(alpha, beta) = (beta/alpha^2, -1/alpha)
    k_std = math.sqrt(cov[0, 0]) / alpha**2
    jb = np.array([beta / alpha**2, -1.0 / alpha])
    b_std = math.sqrt(float(jb @ cov[:2, :2] @ jb))
    theta = alpha * integral + beta * (t - t[0]) + gamma
    return k, b, theta, Estimate(k, k_std), Estimate(b, b_std)


def lowpass(t: np.ndarray, values: np.ndarray, cutoff: float) -> np.ndarray:
    """The IMU's first-order low-pass at ``cutoff`` [Hz] (0: none), one step per sample, as
    pamplate_sim.sensors.ImuModel applies it; started at the first value."""
    if cutoff <= 0:
        return values
    blend = 1.0 - math.exp(-2.0 * math.pi * cutoff * float(np.median(np.diff(t))))
    zi = scipy.signal.lfilter_zi([blend], [1.0, blend - 1.0])
    columns = np.atleast_2d(values.T).T
    out = np.column_stack([scipy.signal.lfilter([blend], [1.0, blend - 1.0], c, zi=zi * c[0])[0]
                           for c in columns.T])
    return out.reshape(values.shape)


@dataclass(frozen=True)
class ValveModel:
    """The valve and muscle effects the plate fit takes into its model (both off: the linear model)."""

    dead_band: bool = False  # the valve's dead band around neutral [V]
    hysteresis: bool = False  # Bouc-Wen hysteresis of the muscles' torque, h and its width in volts of q

    @property
    def nonlinear(self) -> list[str]:
        """Names of the searched parameters, in order."""
        names = ["valve_time_constant", "delay"]
        return names + ["dead_band"] * self.dead_band + ["hysteresis_width"] * self.hysteresis


LINEAR = ValveModel()
#: Bounds, start (None: the STARTS'), scale and the Jacobian's step of each searched parameter [s, s, V, V].
SEARCH = {"valve_time_constant": (TAU_BOUNDS, None, 0.01, 1e-4), "delay": (DELAY_BOUNDS, None, 0.005, 1e-5),
          "dead_band": ((0.0, 0.5), None, 0.01, 1e-4), "hysteresis_width": ((0.005, 1.0), 0.15, 0.05, 1e-4)}


def _plate_fit(rec: Recording, rows: np.ndarray, axis: int, sign: float, k: float, ball_x, window: float,
               neutral: float, cutoff: float, theta: np.ndarray, model: ValveModel):
    """The plate's fit over the IMU samples ``rows`` (``theta`` the angle there); the lag and
    the low-pass run over the whole recording (from its first command), so that they start
    in the right state. Returns the searched parameters (``model.nonlinear``) and the linear
    coefficients (loop gain, [-G h], torque offset, [ball weight], tilt gain) with their
    standard deviations, and the fit."""
    t = rec.imu_t
    rate = (sign * rec.gyro[:, AXES_BY_INDEX[axis]] / k)[rows]
    ids = _window_ids(t[rows], window)
    y = _demean(rate, ids)
    u = rec.valve[:, axis] - neutral
    fixed = [t - t[0]] + ([] if ball_x is None else [_cumulative(t, ball_x)])
    fixed = _demean(np.column_stack([lowpass(t, np.column_stack(fixed), cutoff)[rows],
                                     _cumulative(t[rows], theta)]), ids)
    names = model.nonlinear

    def regressors(p):
        value = dict(zip(names, p, strict=True))
        opening = valve_opening(u, value["dead_band"]) if model.dead_band else u
        tau, delay = value["valve_time_constant"], value["delay"]
        if model.hysteresis:
            columns = lag_integral(rec.valve_t, opening, tau, delay, t, value["hysteresis_width"])
        else:
            columns = (lag_integral(rec.valve_t, opening, tau, delay, t),)
        big_q = lowpass(t, np.column_stack(columns), cutoff)[rows]
        return np.column_stack([_demean(big_q, ids), fixed])

    def solve(p):
        a = regressors(p)
        coef, *_ = np.linalg.lstsq(a, y, rcond=None)
        return coef, y - a @ coef

    lower, upper = ([SEARCH[n][0][side] for n in names] for side in (0, 1))
    best = None
    for tau, d, *band in STARTS if model == LINEAR else NONLINEAR_STARTS:
        start = [tau, d] + [band[0] if n == "dead_band" else SEARCH[n][1] for n in names[2:]]
        result = scipy.optimize.least_squares(lambda p: solve(p)[1], start, bounds=(lower, upper),
                                              x_scale=[SEARCH[n][2] for n in names], diff_step=1e-3)
        if best is None or result.cost < best.cost:
            best = result
    p = best.x
    coef, residual = solve(p)
    # the whole Jacobian at the optimum: the linear columns, and the model's change with p
    columns = [regressors(p)]
    for j in range(len(p)):
        step = SEARCH[names[j]][3]
        up, down = p.copy(), p.copy()
        up[j] += step
        down[j] = max(p[j] - step, lower[j])
        columns.append(((regressors(up) - regressors(down)) @ coef / (up[j] - down[j]))[:, None])
    jac = np.column_stack(columns)
    cov = _covariance(jac, residual, free=len(np.unique(ids)))
    std = np.sqrt(np.diag(cov))
    fit = Fit(t[rows], rate, rate - residual, "rad/s")
    n = len(p)
    return p, std[-n:], coef, std[:-n], fit


def _ball_fit(rec: Recording, rows: np.ndarray, axis: int, t_imu, theta, window: float):
    keep = rec.touching & rows
    t = rec.touch_t[keep]
    x = rec.touch[keep, axis]
    th = np.interp(t, t_imu, theta)
    th2 = np.interp(t, t_imu, _cumulative(t_imu, _cumulative(t_imu, theta)))
    ids = _window_ids(t, window)
    windows, first = np.unique(ids, return_index=True)
    tau = t - t[first[np.searchsorted(windows, ids)]]
    a = _project_lines(np.column_stack([th2, 0.5 * tau**2, th]), ids, tau)
    y = _project_lines(x, ids, tau)
    coef, *_ = np.linalg.lstsq(a, y, rcond=None)
    residual = y - a @ coef
    cov = _covariance(a, residual, free=2 * len(windows))
    fit = Fit(t, x, x - residual, "m")
    return coef, cov, fit


#: gyro component read by each valve index (x axis: angular_velocity.y; y axis: .x).
AXES_BY_INDEX = {index: gyro for index, gyro, _, _ in AXES.values()}


def identify_axis(
    rec: Recording,
    name: str,
    neutral: float = 5.0,
    gravity: float = 9.81,
    gyro_cutoff: float = 0.0,
    window: float = 1.0,
    ball_window: float = 1.0,
    ball: bool = True,
    start: float = -math.inf,
    end: float = math.inf,
    valve_model: ValveModel = LINEAR,
    gyro_range: float = math.inf,
) -> AxisIdentification:
    """Estimates of one axis (``"x"`` or ``"y"``); ``gyro_cutoff`` [Hz] the IMU's low-pass
    (simulator.yaml ``imu.lowpass_cutoff``; 0: none), put into the model; ``gyro_range``
    [rad/s] the gyro's full scale (ImuConfig.gyro_full_scale): a rate read at it was clipped,
    and the fits, which take the reading for the rate, are off. The fits use the
    samples from ``start`` to ``end`` [s], and not the first :data:`SETTLE` seconds of
    commands (the valve lag starts from rest at the first command)."""
    index, gyro_component, sign, accel_component = AXES[name]
    t = rec.imu_t
    first = max(start, rec.valve_t[0] + SETTLE) if len(rec.valve_t) else start
    rows = (t >= first) & (t <= end)
    touch_rows = (rec.touch_t >= first) & (rec.touch_t <= end)
    if rows.sum() < 100 or len(rec.valve_t) < 100:
        raise ValueError(f"too few samples to identify ({rows.sum()} IMU from {first:.3f} s to {end:.3f} s, "
                         f"{len(rec.valve_t)} commands)")
    accel_angle = np.arcsin(np.clip(rec.accel[rows, accel_component] / gravity, -1.0, 1.0))
    k, b, theta, k_est, b_est = _gyro_calibration(t[rows], sign * rec.gyro[rows, gyro_component], accel_angle)
    with_ball = ball and np.count_nonzero(rec.touching & touch_rows) > 100
    ball_x = np.interp(t, rec.touch_t[rec.touching], rec.touch[rec.touching, index]) if with_ball else None
    searched, searched_std, coef, coef_std, plate = _plate_fit(rec, rows, index, sign, k, ball_x, window, neutral,
                                                                gyro_cutoff, theta, valve_model)
    gain, gain_std = coef[0], math.hypot(coef_std[0], abs(coef[0]) * k_est.std / k)
    estimates = {"loop_gain": Estimate(gain, gain_std)}
    estimates |= {name: Estimate(value, std)
                  for name, value, std in zip(valve_model.nonlinear, searched, searched_std, strict=True)}
    if valve_model.hysteresis:  # coef[1] = -G h
        h = -coef[1] / gain
        estimates["hysteresis"] = Estimate(h, math.hypot(coef_std[1] / gain, h * gain_std / gain))
        coef, coef_std = np.delete(coef, 1), np.delete(coef_std, 1)
    estimates |= {
        # the IMU component's bias: w_m = sign * gyro, so gyro's bias is sign * b
        "gyro_bias": Estimate(sign * b, b_est.std),
        "gyro_scale": Estimate(k - 1.0, k_est.std),
        "torque_offset": Estimate(coef[1], coef_std[1]),
        "tilt_gain": Estimate(coef[-1], coef_std[-1]),
    }
    ball_fit = None
    if with_ball:
        estimates["ball_weight"] = Estimate(coef[2], coef_std[2])
        (m_th2, m_quad, k_c), cov, ball_fit = _ball_fit(rec, touch_rows, index, t[rows], theta, ball_window)
        rolling, offset = -m_th2, m_quad / m_th2
        grad = np.array([-m_quad / m_th2**2, 1.0 / m_th2])
        estimates["rolling_gain"] = Estimate(rolling, math.sqrt(cov[0, 0]))
        estimates["level_offset"] = Estimate(offset, math.sqrt(float(grad @ cov[:2, :2] @ grad)))
        estimates["rolling_lever"] = Estimate(k_c, math.sqrt(cov[2, 2]))
    peak = float(np.abs(theta).max())
    warnings = () if peak <= LINEAR_ANGLE else (
        f"axis {name}: the plate reached {peak:.3f} rad, beyond the linear range ({LINEAR_ANGLE} rad) the fits "
        f"assume: lower excitation.amplitude, or set delay.command to a better guess, and repeat",)
    clipped = int(np.count_nonzero(np.abs(rec.gyro[rows, gyro_component]) >= (1 - GYRO_CLIP_MARGIN) * gyro_range))
    if clipped:
        warnings += (f"axis {name}: the gyro read its full scale ({gyro_range:.3g} rad/s) on {clipped} of "
                     f"{rows.sum()} samples: the rate was clipped there and the fits are off: lower "
                     f"excitation.amplitude and repeat",)
    steps = np.diff(rec.valve_t)
    lost = int(np.count_nonzero(steps > 1.5 * np.median(steps)))
    if lost > MAX_LOST_COMMANDS * len(steps):
        warnings += (f"axis {name}: {lost} gaps in the recorded valve commands (a recorder that lost messages?): "
                     f"the valve input between them is not known and the fit is not to be trusted",)
    return AxisIdentification(name, estimates, plate, ball_fit, warnings, peak, clipped)


def identify(rec: Recording, **kwargs) -> dict[str, AxisIdentification]:
    """Both axes (keyword arguments: :func:`identify_axis`)."""
    return {name: identify_axis(rec, name, **kwargs) for name in AXES}


def combine(results: list[dict[str, AxisIdentification]]) -> dict[str, dict[str, Estimate]]:
    """Per axis and quantity, the inverse-variance weighted mean of several experiments'
    estimates (a plate-only experiment gives no ball quantities: those come from the others)."""
    combined: dict[str, dict[str, Estimate]] = {}
    for name in AXES:
        values: dict[str, list[Estimate]] = {}
        for result in results:
            for quantity, estimate in result[name].estimates.items():
                values.setdefault(quantity, []).append(estimate)
        combined[name] = {quantity: weighted_mean(estimates) for quantity, estimates in values.items()}
    return combined


def weighted_mean(estimates: list[Estimate]) -> Estimate:
    """Inverse-variance weighted mean and its standard deviation."""
    weights = np.array([1.0 / max(e.std, 1e-300) ** 2 for e in estimates])
    return Estimate(float(np.dot(weights, [e.value for e in estimates]) / weights.sum()),
                    float(1.0 / math.sqrt(weights.sum())))


def tilt_gains(params: PlantParams) -> np.ndarray:
    """(2,) d theta_ddot / d theta (x, y) of the linear model of ``params``: the muscles' stiffness."""
    a, _ = linear_model(params)
    return np.array([a[5, 4], a[7, 6]])


def loop_gains(params: PlantParams) -> np.ndarray:
    """(2,) G = theta_ddot per volt off neutral in steady state (x, y) of the linear model of ``params``."""
    a, _ = linear_model(params)
    return np.array([a[5, 8], a[7, 9]]) * np.array(params.valve_gains)


@dataclass(frozen=True)
class Overlay:
    """What plant.yaml can hold of the estimates, on top of ``base``."""

    params: PlantParams  # base with the valve gains, valve_time_constant and the springs identified
    valve_gains: tuple[Estimate, Estimate]  # [Pa/V] beam x's valve, beam y's
    valve_time_constant: Estimate  # [s]
    muscle_stiffness: tuple[Estimate, Estimate]  # [N m/rad] beam x's pair, beam y's
    command_delay: Estimate  # [s] for controller.yaml delay.command
    #: controller.yaml valve.* identified (ValveModel), per axis (x, y): dead_band [V], hysteresis and
    #: hysteresis_width [Pa]
    valve: dict[str, tuple[Estimate, Estimate]] = field(default_factory=dict)


def compensated(base: ValveCompensation, valve: dict[str, tuple[Estimate, Estimate]]) -> ValveCompensation:
    """``base`` (controller.yaml valve.*) with the identified ``valve`` (Overlay.valve) in its place."""
    return replace(base, **{name: tuple(float(e.value) for e in pair) for name, pair in valve.items()})


def valve_estimates(estimates: dict[str, dict[str, Estimate]],
                    valve_gains: tuple[float, float]) -> dict[str, tuple[Estimate, Estimate]]:
    """What controller.yaml ``valve.*`` can hold of each axis's identified dead band and
    hysteresis: the hysteresis and its width in Pa (h and w are in volts of q: times the
    axis's valve gain in the overlay), the hysteresis where it is positive and below its width (0 otherwise:
    nothing to compensate, or no inverse). Positive, not positive by twice its standard
    deviation: a hysteresis left uncompensated costs more than one compensated in excess
    (docs/control.md, session 15: plant 56's 15 kPa on x left uncompensated held the ball in a
    10 mm limit cycle; compensated as identified, it settled in 2.4 s)."""
    per_axis = [estimates[n] for n in AXES]
    valve = {}
    if all("dead_band" in e for e in per_axis):
        valve["dead_band"] = tuple(e["dead_band"] for e in per_axis)
    if all("hysteresis" in e for e in per_axis):
        hysteresis, width = [], []
        for e, gain in zip(per_axis, valve_gains, strict=True):
            h, w = e["hysteresis"], e["hysteresis_width"]
            invertible = 0.0 < h.value < w.value
            hysteresis.append(Estimate(h.value * gain if invertible else 0.0, h.std * gain))
            width.append(Estimate(w.value * gain, w.std * gain))
        valve["hysteresis"], valve["hysteresis_width"] = tuple(hysteresis), tuple(width)
    return valve


def plant_overlay(estimates: dict[str, dict[str, Estimate]], base: PlantParams) -> Overlay:
    """Each axis's valve gain from its own loop gain (the geometry of ``base`` kept: J and K come
    from measured lengths and masses, so the gain also holds the axis's error in J and K), one
    time constant and one delay as inverse-variance means of the axes (plant.yaml and
    controller.yaml have one of each), and each axis's muscle stiffness from its own tilt gain
    on the base's inertia (0 when it is less: the plant has no negative spring)."""
    gains = np.array([estimates[n]["loop_gain"].value for n in AXES])
    for name, gain in zip(AXES, gains, strict=True):
        if not (np.isfinite(gain) and gain > 0):
            # measured (docs/identification.md, Limits): a valve dead band as wide as the excitation, or a strong
            # muscle spring under a loop designed without it, give such gains
            raise ValueError(
                f"axis {name}: the identified loop gain {gain:.4g} rad/s^2/V is not positive: the experiment "
                f"did not move the plate as the linear model assumes (a valve dead band or muscle hysteresis as "
                f"large as excitation.amplitude, a muscle spring the plate loop was not designed for); no overlay")
    # One gain per valve: one for both (the axes' geometric mean) left each axis's design loop
    # gain 0.68-1.50 of the plant's where the beams' inertias were off by unlike amounts (docs/control.md).
    valve_gains = tuple(Estimate(kv * ratio, kv * ratio * estimates[n]["loop_gain"].std / gain)
                        for n, kv, ratio, gain in zip(AXES, base.valve_gains, gains / loop_gains(base), gains,
                                                      strict=True))
    tau, delay = (weighted_mean([estimates[n][q] for n in AXES]) for q in ("valve_time_constant", "delay"))
    springless = tilt_gains(base.with_springs(0.0))
    per_unit = tilt_gains(base.with_springs(1.0)) - springless  # [1/s^2 per N m/rad]
    # One spring per axis: each pair of muscles has its own pressure and length, and the two
    # differ up to 2:1 (one spring for both, their mean, left designs that overshot: docs/control.md).
    stiffness = tuple(Estimate((estimates[n]["tilt_gain"].value - springless[i]) / per_unit[i],
                               estimates[n]["tilt_gain"].std / abs(per_unit[i])) for i, n in enumerate(AXES))
    kv = tuple(float(g.value) for g in valve_gains)
    params = replace(base.with_springs(*(max(k.value, 0.0) for k in stiffness)).with_valve_gains(*kv),
                     valve_time_constant=tau.value)
    return Overlay(params, valve_gains, tau, stiffness, delay, valve_estimates(estimates, kv))

