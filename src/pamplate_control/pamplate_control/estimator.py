"""Kalman filter for the 10-element plant state and the gyro's two biases, from
asynchronous sensor samples.

No ROS here. The filter runs on the controller's clock: :meth:`KalmanEstimator.predict`
propagates mean and covariance over the elapsed period with the valve command that was
actually applied (after saturation); the samples received since then update the
estimate together, in one joint update (one 6x6 solve: cheaper than six scalar
updates, and the same result). The touchscreen's X and Y, and the IMU, carry their
own sample instants: a sample taken ``age`` seconds before the filter time is compared
with the state retrodicted to that instant,

    x(t - age) = Phi(-age) (x(t) - Gamma(age) u),

with the valve commands actually held over that interval (one Gamma per period), so
its row is ``c Phi(-age)`` (process noise over ``age`` neglected, as in measurement
retrodiction). A missing sample is simply not applied; the covariance grows until the
next one. In steady state, with every sample on time, this is the stationary filter
of ``control.dlqe`` (:meth:`KalmanEstimator.steady_state`, checked by the tests).

Offset-free control: with a :class:`DisturbanceConfig` the filter also learns two
constant disturbances per axis (random walks, the disturbance model of offset-free MPC,
Pannocchia & Rawlings 2003): a plate-level offset (the plant behaves as if the plate
were tilted by it more than the IMU reads: the ball rests where the sensors read
``-level``) and an input-equivalent valve offset in volts (unequal muscles, a torque
offset, a valve's null shift). One per axis for each of the two sensors beside the
gyro, whose bias is the third: every steady innovation is explained, so the ball's
steady state has no offset. :meth:`KalmanEstimator.compensation` gives the shift of the
reference state and input that cancels them (the steady-state target of the model
with the disturbances, the ball at its reference).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache

import control
import numpy as np
from pamplate_runtime.config import documented
from pamplate_sim.plant import STATE_SIZE
from scipy.linalg import expm

#: Discretizations are cached per elapsed time rounded to this step [s].
TIME_QUANTUM = 1e-4
#: Discretizations kept (every age up to max_age is precomputed): an older sample would
#: evict them and cost an expm (about a millisecond) per control period.
TABLE_SIZE = 4096
#: The oldest sample the precomputed tables cover [s].
MAX_SAMPLE_AGE = (TABLE_SIZE - 1) * TIME_QUANTUM
#: The measurements checked for jumps (``gate`` of :meth:`KalmanEstimator.update`).
GATED = ("touch_x", "touch_y")
#: The filter's state: the plant's 10, then the gyro's bias along angular_velocity.x and .y.
GYRO_BIAS = (STATE_SIZE, STATE_SIZE + 1)
FILTER_SIZE = STATE_SIZE + len(GYRO_BIAS)
#: With a DisturbanceConfig, then: level offsets about x and y [rad], valve offsets x and y [V].
DISTURBANCE = tuple(range(FILTER_SIZE, FILTER_SIZE + 4))
#: Plant states whose A column a level offset shares (it acts as a plate angle on the ball).
_ANGLE_STATES = (4, 6)
#: States the learnt constants live in: they belong to the rig, a restart keeps them.
_KEPT = slice(STATE_SIZE, None)
#: The ball's states (x, x_dot, y, y_dot), first in the state order.
_BALL = slice(0, 4)


@dataclass(frozen=True)
class EstimatorConfig:
    """Noise model of the filter (standard deviations and densities) and the IMU's lag."""

    touch_position: float = documented("m", "touchscreen position noise per sample (std)")
    gyro_rate: float = documented("rad/s", "gyro noise per sample (std); the bias is estimated")
    accelerometer: float = documented("m/s^2", "accelerometer noise per sample (std), vibration included")
    ball_acceleration: float = documented("m/s^2/sqrt(Hz)", "unmodelled ball acceleration (friction, bumps), density")
    plate_angular_acceleration: float = documented("rad/s^2/sqrt(Hz)", "unmodelled plate torque, density")
    pressure_rate: float = documented("Pa/s/sqrt(Hz)", "unmodelled valve and muscle dynamics, density")
    gyro_bias_drift: float = documented("rad/s/sqrt(s)", "random walk of the gyro bias (temperature drift), density")
    initial_position: float = documented("m", "std of the ball position when the filter (re)starts")
    initial_velocity: float = documented("m/s", "std of the ball velocity when the filter (re)starts")
    initial_angle: float = documented("rad", "std of the plate angle when the filter (re)starts")
    initial_angular_rate: float = documented("rad/s", "std of the plate rate when the filter (re)starts")
    initial_pressure_difference: float = documented("Pa", "std of the pressure difference when the filter (re)starts")
    initial_gyro_bias: float = documented("rad/s", "std of the gyro bias when the filter first starts")
    imu_delay: float = documented("s", "IMU low-pass delay, added to each IMU sample's age, 1/(2 pi f_c)")

    def __post_init__(self) -> None:
        for name, value in vars(self).items():
            positive = name != "imu_delay"
            if not (np.isfinite(value) and (value > 0 if positive else value >= 0)):
                raise ValueError(f"estimator.{name} must be {'positive' if positive else '>= 0'}, got {value}")

    def process_density(self) -> np.ndarray:
        """Diagonal spectral density of the continuous process noise, in filter state order."""
        ball, plate, pressure = self.ball_acceleration**2, self.plate_angular_acceleration**2, self.pressure_rate**2
        bias = self.gyro_bias_drift**2
        return np.array([0.0, ball, 0.0, ball, 0.0, plate, 0.0, plate, pressure, pressure, bias, bias])

    def initial_covariance(self) -> np.ndarray:
        axis = (self.initial_position, self.initial_velocity)
        plate = (self.initial_angle, self.initial_angular_rate)
        std = np.array([*axis, *axis, *plate, *plate, *(self.initial_pressure_difference,) * 2,
                        *(self.initial_gyro_bias,) * 2])
        return np.diag(std**2)


@dataclass(frozen=True)
class DisturbanceConfig:
    """The constant disturbances learnt for offset-free control (random walks)."""

    level_drift: float = documented("rad/sqrt(s)", "random walk of the plate-level offset (about x, y), density")
    input_drift: float = documented("V/sqrt(s)", "random walk of the input-equivalent valve offset, density")
    initial_level: float = documented("rad", "std of the plate-level offset when the filter first starts")
    initial_input: float = documented("V", "std of the valve offset when the filter first starts")

    def __post_init__(self) -> None:
        values = vars(self)
        if not all(np.isfinite(v) and v >= 0 for v in values.values()) or (self.enabled and 0 in values.values()):
            raise ValueError(f"disturbance.* must be all positive (learnt) or all 0 (off), got {values}")

    @property
    def enabled(self) -> bool:
        """All four zero: no disturbance states, the filter without them."""
        return any(vars(self).values())

    def process_density(self) -> np.ndarray:
        return np.array([self.level_drift] * 2 + [self.input_drift] * 2) ** 2

    def initial_variance(self) -> np.ndarray:
        return np.array([self.initial_level] * 2 + [self.initial_input] * 2) ** 2


@dataclass(frozen=True)
class Measurement:
    """A scalar measurement: row ``c`` on the state and its noise standard deviation."""

    name: str
    c: np.ndarray
    std: float


def measurements(config: EstimatorConfig, gravity: float, size: int = FILTER_SIZE) -> dict[str, Measurement]:
    """The rig's sensors as rows on the filter state of ``size`` (REP-103 IMU axes, plate frame)."""

    def row(entries: dict[int, float]) -> np.ndarray:
        c = np.zeros(size)
        for index, value in entries.items():
            c[index] = value
        return c

    return {
        m.name: m
        for m in (
            Measurement("touch_x", row({0: 1.0}), config.touch_position),
            Measurement("touch_y", row({2: 1.0}), config.touch_position),
            # angular_velocity.x = theta_y_dot + bias_x, angular_velocity.y = -theta_x_dot + bias_y
            Measurement("gyro_x", row({7: 1.0, GYRO_BIAS[0]: 1.0}), config.gyro_rate),
            Measurement("gyro_y", row({5: -1.0, GYRO_BIAS[1]: 1.0}), config.gyro_rate),
            # specific force on the tilted plate: a_x = g sin(theta_x), a_y = g sin(theta_y)
            Measurement("accel_x", row({4: gravity}), config.accelerometer),
            Measurement("accel_y", row({6: gravity}), config.accelerometer),
        )
    }


class KalmanEstimator:
    """Time-varying Kalman filter on the continuous linear model (A, B), its state
    extended by the gyro's two biases (random walks, seen by the gyro rows only) and,
    with ``disturbance``, by the four constant disturbances (:data:`DISTURBANCE`).

    Internally the state is scaled by the initial standard deviations (metres next to
    pascals would put 14 decades between covariance entries and break the update
    numerically); :attr:`x`, :attr:`gyro_bias` and :attr:`p` are in SI units.

    ``ball=False`` (no ball on the plate, (A, B) without it): the ball's states stay at 0,
    decoupled and not observed (no touch is fused), and :meth:`steady_state` is the
    stationary filter of the other states.
    """

    def __init__(
        self,
        a: np.ndarray,
        b: np.ndarray,
        config: EstimatorConfig,
        gravity: float,
        max_age: float,
        disturbance: DisturbanceConfig | None = None,
        level_columns: np.ndarray | None = None,
        ball: bool = True,
    ):
        disturbance = disturbance if disturbance is not None and disturbance.enabled else None
        self.config, self.max_age, self.disturbance_config = config, max_age, disturbance
        self.ball = ball
        self.size = FILTER_SIZE + (0 if disturbance is None else len(DISTURBANCE))
        self.rows = measurements(config, gravity, self.size)
        variance, density = np.diag(config.initial_covariance()), config.process_density()
        a_full, b_full = np.zeros((self.size, self.size)), np.zeros((self.size, np.shape(b)[1]))
        a_full[:STATE_SIZE, :STATE_SIZE], b_full[:STATE_SIZE] = a, b  # the biases stay put
        self._target = np.zeros((STATE_SIZE + b_full.shape[1], 0))
        if disturbance is not None:
            variance = np.concatenate([variance, disturbance.initial_variance()])
            density = np.concatenate([density, disturbance.process_density()])
            # a level offset acts as an angle on gravity (pamplate_sim.plant.level_offset_columns:
            # not on the muscles' spring; the angle's own columns without one), the offset as a volt
            level = a[:, list(_ANGLE_STATES)] if level_columns is None else level_columns
            columns = np.column_stack([level, b])
            a_full[:STATE_SIZE, list(DISTURBANCE)] = columns
            self._target = _steady_target(a, b, columns)
        self._scale = s = np.sqrt(variance)
        self._initial = np.diag(variance / s**2)
        self.a, self.b = a_full / s[:, None] * s[None, :], b_full / s[:, None]
        self._c = {name: m.c * s for name, m in self.rows.items()}
        self._variance = {name: m.std**2 for name, m in self.rows.items()}
        n, m = self.b.shape
        self._density = np.diag(density / s**2)
        self._augmented = np.zeros((n + m, n + m))
        self._augmented[:n, :n], self._augmented[:n, n:] = self.a, self.b
        self._transition = lru_cache(maxsize=TABLE_SIZE)(self._compute_transition)
        self._noise = lru_cache(maxsize=TABLE_SIZE)(self._compute_noise)
        # Every sample age and every period up to max_age: no expm while running (one
        # costs about a millisecond, the whole control period's budget). The tables are
        # shared by every filter of the same model (a batch of loops on one design).
        max_steps = round(max_age / TIME_QUANTUM)
        self._tables = _tables(_Model(self._augmented, self._density), max_steps)
        # Each measurement's row on the state at every age: c Phi(-age), (steps, names, 12).
        self._names = {name: i for i, name in enumerate(self._c)}
        c = np.array(list(self._c.values()))
        self._retrodicted_rows = np.array([c @ self._transition(k)[2] for k in range(max_steps + 1)])
        self._x, self._p = np.zeros(self.size), self._initial.copy()

    @property
    def x(self) -> np.ndarray:
        """Plant state estimate (10,) in SI units."""
        return self._x[:STATE_SIZE] * self._scale[:STATE_SIZE]

    @property
    def gyro_bias(self) -> np.ndarray:
        """[rad/s] estimated bias of the gyro's angular_velocity.x and .y (2,)."""
        return self._x[list(GYRO_BIAS)] * self._scale[list(GYRO_BIAS)]

    @property
    def disturbance(self) -> np.ndarray:
        """Learnt (level x, level y [rad], valve offset x, y [V]); zeros without a DisturbanceConfig."""
        if self.disturbance_config is None:
            return np.zeros(len(DISTURBANCE))
        return self._x[list(DISTURBANCE)] * self._scale[list(DISTURBANCE)]

    def compensation(self) -> tuple[np.ndarray, np.ndarray]:
        """(state shift (10,), input shift (2,) [V]) to add to the reference state and the
        feedforward so that the learnt disturbances leave the ball at its reference."""
        shift = self._target @ self.disturbance[: self._target.shape[1]]
        return shift[:STATE_SIZE], shift[STATE_SIZE:]

    @property
    def p(self) -> np.ndarray:
        """Covariance in SI units: the plant state, the two gyro biases, the disturbances."""
        return self._p * np.outer(self._scale, self._scale)

    def reset(self) -> None:
        """Forget the plant state: mean zero, the configured initial covariance. The gyro
        bias and the disturbances learnt so far stay, with their covariance (they belong
        to the rig, not to the ball), unless they are not finite any more."""
        kept, covariance = self._x[_KEPT], self._p[_KEPT, _KEPT]
        self._x, self._p = np.zeros(self.size), self._initial.copy()
        if np.all(np.isfinite(kept)) and np.all(np.isfinite(covariance)):
            self._x[_KEPT], self._p[_KEPT, _KEPT] = kept, covariance

    def _compute_transition(self, steps: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Phi(dt), Gamma(dt) and Phi(-dt) for dt = steps * TIME_QUANTUM."""
        if steps < len(self._tables):
            return self._tables[steps][0]
        return _transition(self._augmented, self.size, steps)

    def _compute_noise(self, steps: int) -> np.ndarray:
        """Process covariance Qd(dt) (Van Loan) for dt = steps * TIME_QUANTUM."""
        if steps < len(self._tables):
            return self._tables[steps][1]
        return _noise(self._augmented, self._density, self.size, steps)

    def predict(self, dt: float, u: np.ndarray) -> None:
        """Propagate over ``dt`` [s] with the valve voltage off neutral ``u`` held (ZOH)."""
        steps = max(0, round(dt / TIME_QUANTUM))
        phi, gamma, _ = self._transition(steps)
        self._x = phi @ self._x + gamma @ u
        p = phi @ self._p @ phi.T + self._noise(steps)
        self._p = (p + p.T) / 2

    def predicted(self, inputs: Sequence[tuple[float, np.ndarray]]) -> np.ndarray:
        """The plant state (10,) the mean predicts after ``inputs``, (duration [s], u [V off
        neutral]) held one after the other, oldest first; the filter itself is unchanged."""
        x = self._x
        for duration, u in inputs:
            phi, gamma, _ = self._transition(max(0, round(duration / TIME_QUANTUM)))
            x = phi @ x + gamma @ u
        return x[:STATE_SIZE] * self._scale[:STATE_SIZE]

    def update(
        self,
        samples: Sequence[tuple[str, float, float]],
        inputs: Sequence[tuple[float, np.ndarray]],
        gate: tuple[float, float] | None = None,
    ) -> list[tuple[str, float]]:
        """Fuse ``samples``, each (name, value, age [s] before the filter time), jointly.

        ``inputs``: the valve commands held over the recent past, newest first, as
        (duration [s], u [V off neutral]); the last one is taken to extend as far back
        as needed. ``gate`` = (absolute, sigmas), for the touchscreen: a position whose
        innovation exceeds both the absolute limit and that many predicted standard
        deviations jumped, the model cannot explain it. Then nothing is fused and the
        (name, value) of the jumped samples are returned; else an empty list.
        """
        steps = [round(age / TIME_QUANTUM) for _, _, age in samples]
        if max(steps) >= len(self._retrodicted_rows):
            raise ValueError(f"a sample older than max_age ({self.max_age} s) cannot be fused")
        rows = self._retrodicted_rows[steps, [self._names[name] for name, _, _ in samples]]
        # x(t - age) = Phi(-age) (x(t) - w): w is what the held commands did since.
        forced = {k: self._forced_response(k, inputs) for k in set(steps)}
        before = self._x - np.array([forced[k] for k in steps])
        innovation = np.array([value for _, value, _ in samples]) - np.einsum("ij,ij->i", rows, before)
        ph = self._p @ rows.T
        covariance = rows @ ph + np.diag([self._variance[name] for name, _, _ in samples])
        if gate is not None:
            limit = np.maximum(gate[0], gate[1] * np.sqrt(np.diag(covariance)))
            jumped = [
                (name, value)
                for (name, value, _), off, lim in zip(samples, np.abs(innovation), limit, strict=True)
                if name in GATED and off > lim
            ]
            if jumped:
                return jumped
        gain = np.linalg.solve(covariance, ph.T).T
        self._x = self._x + gain @ innovation
        p = self._p - gain @ ph.T
        self._p = (p + p.T) / 2
        return []

    def _forced_response(self, steps: int, inputs) -> np.ndarray:
        """The state change by now that the commands held over the last ``steps`` time
        quanta caused. The pieces' ends are rounded to quanta, not their lengths: a piece
        shorter than a quantum (a command that began to act a rounding error before now, as
        with a delay.command of whole periods) rounds to nothing and the older ones still count."""
        response, elapsed, end = np.zeros(self.size), 0, 0.0
        for k, (duration, u) in enumerate(inputs):
            end += duration
            reach = steps if k == len(inputs) - 1 else min(round(end / TIME_QUANTUM), steps)
            if reach > elapsed:
                # held over [now - reach, now - elapsed], then carried on to now
                change = self._transition(reach - elapsed)[1] @ u
                response += change if elapsed == 0 else self._transition(elapsed)[0] @ change
                elapsed = reach
            if elapsed >= steps:
                break
        return response

    def steady_state(self, period: float, names: tuple[str, ...]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``control.dlqe`` at ``period`` with ``names`` all sampled each period: (gain L, prior P, poles);
        without a ball, on the filter's states but the ball's (decoupled, not observed)."""
        steps = round(period / TIME_QUANTUM)
        keep = np.arange(0 if self.ball else _BALL.stop, self.size)
        phi, q = self._transition(steps)[0][np.ix_(keep, keep)], self._noise(steps)[np.ix_(keep, keep)]
        c = np.array([self._c[n] for n in names])[:, keep]
        r = np.diag([self._variance[n] for n in names])
        gain, prior, poles = control.dlqe(phi, np.eye(len(keep)), c, q, r)
        s = self._scale[keep]
        return np.asarray(gain) * s[:, None], np.asarray(prior) * np.outer(s, s), np.asarray(poles)


class _Model:
    """The scaled (augmented A B, process density) of a filter, hashable by value."""

    def __init__(self, augmented: np.ndarray, density: np.ndarray):
        self.augmented, self.density = augmented, density
        self._key = (augmented.shape, augmented.tobytes(), density.tobytes())

    def __hash__(self) -> int:
        return hash(self._key)

    def __eq__(self, other) -> bool:
        return isinstance(other, _Model) and self._key == other._key


@lru_cache(maxsize=8)
def _tables(model: _Model, max_steps: int) -> tuple[tuple[tuple, np.ndarray], ...]:
    """(transition, noise) at every step up to ``max_steps``, read-only: shared by filters."""
    n = model.density.shape[0]
    tables = []
    for steps in range(max_steps + 1):
        transition = _transition(model.augmented, n, steps)
        noise = _noise(model.augmented, model.density, n, steps, transition[0])
        for array in (*transition, noise):
            array.setflags(write=False)
        tables.append((transition, noise))
    return tuple(tables)


def _transition(augmented: np.ndarray, n: int, steps: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Phi(dt), Gamma(dt) and Phi(-dt) for dt = steps * TIME_QUANTUM."""
    both = expm(augmented * steps * TIME_QUANTUM)
    phi, gamma = both[:n, :n], both[:n, n:]
    return phi, gamma, np.linalg.inv(phi)


def _noise(augmented: np.ndarray, density: np.ndarray, n: int, steps: int, phi: np.ndarray | None = None) -> np.ndarray:
    """Process covariance Qd(dt) (Van Loan) for dt = steps * TIME_QUANTUM."""
    a = augmented[:n, :n]
    van_loan = np.zeros((2 * n, 2 * n))
    van_loan[:n, :n], van_loan[:n, n:], van_loan[n:, n:] = -a, density, a.T
    blocks = expm(van_loan * steps * TIME_QUANTUM)
    phi = _transition(augmented, n, steps)[0] if phi is None else phi
    q = phi @ blocks[:n, n:]
    return (q + q.T) / 2


def _steady_target(a: np.ndarray, b: np.ndarray, columns: np.ndarray) -> np.ndarray:
    """Matrix from the disturbances to the (state, input) shift of the steady state with
    the ball positions unchanged: ``A dx + B du + columns d = 0``, ``dx_pos = 0``."""
    n, m = b.shape
    position = np.zeros((m, n))
    position[[0, 1], [0, 2]] = 1.0  # the ball's x and y
    system = np.block([[a, b], [position, np.zeros((m, m))]])
    return np.linalg.solve(system, np.vstack([-columns, np.zeros((m, columns.shape[1]))]))
