"""One controller period: fuse the new samples, check for faults, compute the valve command.

No ROS here: the controller node feeds it messages converted to floats (times in
seconds on the node's clock) and publishes what :meth:`ControlLoop.step` returns; the
closed-loop tests and the benchmark drive the very same object against the batch
simulator. The law (:mod:`pamplate_control.law`: LQR, u = u_ff - K (x_hat - x_ref), or
MPC) gives the voltage off neutral; the loop adds the neutral voltage and clips it to
the valve range. The applied (clipped) voltage drives the estimator's prediction.

Known delays (:class:`LoopDelays`) are part of the design: a command acts
``delay.command`` after its period, so the estimator is driven by the commands that
were really acting (each one from its period plus the delay), and the law gets the
state predicted to the instant its command takes effect, with the commands already
sent and still in flight (a Smith-type predictor on the estimator's model), and the
reference at that instant. Sample stamps that lag their instant by ``delay.sensor``
are moved back by it. The estimator's learnt disturbances enter the law as shifts of
its reference state and feedforward (offset-free control).

``plate_only`` (controller.yaml ``mode: plate``, no ball on the plate): the law holds the
plate level (reference state 0) from the IMU alone; touchscreen samples are ignored, and
neither a silent touchscreen nor no touch is a fault (a stale IMU still is).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np
from pamplate_runtime.config import documented
from pamplate_runtime.stamps import Refusal, Refusals, check_age
from pamplate_sim.plant import PlantParams

from pamplate_control import failsafe
from pamplate_control.estimator import KalmanEstimator
from pamplate_control.feedforward import ORDER, POSITION_STATES, Feedforward
from pamplate_control.law import ControlLaw, LawInput, LawOutput
from pamplate_control.lqr import LqrDesign
from pamplate_control.valve_compensation import NO_COMPENSATION, HysteresisCompensator, ValveCompensation

#: A touchscreen innovation beyond this many predicted standard deviations (and the
#: configured distance) is a jump, not noise.
JUMP_SIGMAS = 10.0

#: Faults after which the estimate means nothing any more: the estimator restarts. A stale
#: sensor alone does not: the model carries the estimate through the gap.
RESTART_FAULTS = failsafe.FAULT_BALL_LIFTED | failsafe.FAULT_NON_FINITE | failsafe.FAULT_CONFLICTING_PUBLISHERS
#: [s] longest sensor outage the estimate is carried through before it restarts.
MAX_COAST = 0.5

# The reference's Taylor series as a matrix: entry (k, j) is h^(j-k) / (j-k)! for j >= k.
_row, _column = np.indices((ORDER + 1, ORDER + 1))
_TAYLOR_ORDER = np.maximum(_column - _row, 0)
_TAYLOR_FACTORIAL = np.array([[math.factorial(n) for n in row] for row in _TAYLOR_ORDER], dtype=float)
_TAYLOR_UPPER = (_column >= _row).astype(float)
#: Refusal kind of a set-point beyond the plate or the actuators (besides the stamps' kinds).
INFEASIBLE = "infeasible"
#: Points of the carried-forward set-point (over failsafe.reference_timeout) a new one is checked at.
REFERENCE_CHECKS = 9


def _taylor(h) -> np.ndarray:
    """(..., ORDER+1, ORDER+1): derivatives at t + h from those at t (h >= 0; h of any shape)."""
    h = np.maximum(np.asarray(h, dtype=float), 0.0)[..., None, None]
    return h**_TAYLOR_ORDER / _TAYLOR_FACTORIAL * _TAYLOR_UPPER


def _reference_map(taylor: np.ndarray, feedforward: Feedforward) -> np.ndarray:
    """(M, 8, (ORDER+1) * 2): flattened set-point derivatives to failsafe.REFERENCE_COLUMNS (ball
    position, plate angles, pressure differences, feedforward voltages) at the M offsets of ``taylor``."""
    m, k = taylor.shape[:2]
    gains = np.concatenate([feedforward.state_gain[:, [4, 6, 8, 9], :], feedforward.input_gain], axis=1)
    position = np.zeros((m, 2, k, 2))
    position[:, 0, :, 0] = position[:, 1, :, 1] = taylor[:, 0, :]
    return np.concatenate([position, np.einsum("kij,mkl->milj", gains, taylor)], axis=1).reshape(m, 8, k * 2)


#: [s] longest delay accepted (the command history holds 64 periods).
MAX_DELAY = 0.1


@dataclass(frozen=True)
class LoopDelays:
    """Transport delays the loop designs for (controller.yaml ``delay.*``)."""

    command: float = documented("s", "from a period to its command acting on the valves (USB, driver, valve)")
    sensor: float = documented("s", "how much a sample's stamp lags its instant (0: stamps are sample instants)")

    def __post_init__(self) -> None:
        for name, value in vars(self).items():
            if not (np.isfinite(value) and 0 <= value <= MAX_DELAY):
                raise ValueError(f"delay.{name} must be in [0, {MAX_DELAY}] s, got {value}")


@dataclass
class Command:
    """The result of one period."""

    voltage: np.ndarray  # [V] absolute valve voltages (x, y)
    saturated: np.ndarray  # (2,) bool, the command was clipped
    mode: int  # failsafe.MODE_*
    faults: int  # failsafe.FAULT_* bit set
    message: str
    estimate: np.ndarray | None  # (10,) state estimate at the period's time; None while reset
    reference_state: np.ndarray | None  # (10,) x_ref the law used; None while reset
    law: LawOutput | None = None  # what the law reported; None when it did not run


@dataclass
class _Samples:
    received: list = field(default_factory=list)  # (stamp, arguments): not yet checked against the clock
    pending: list = field(default_factory=list)  # (stamp, measurement name, value)
    last_stamp: float | None = None
    finite: bool = True
    refusals: Refusals = field(default_factory=Refusals)
    refused: str | None = None  # the latest refusal since the newest accepted sample

    def taken(self, stamp: float) -> bool:
        """A sample not newer than the last one taken is that one again (a lock-step simulator
        repeats its first boundary's for a controller that joined late): fusing it twice would
        count it twice."""
        return self.last_stamp is not None and stamp <= self.last_stamp


class ControlLoop:
    def __init__(
        self,
        params: PlantParams,
        law: ControlLaw,
        estimator: KalmanEstimator,
        feedforward: Feedforward,
        config: failsafe.FailsafeConfig,
        use_feedforward: bool = True,
        delays: LoopDelays = LoopDelays(0.0, 0.0),
        valve: ValveCompensation = NO_COMPENSATION,
        plate_only: bool = False,
    ):
        self.params, self.law, self.estimator, self.feedforward = params, law, estimator, feedforward
        self.config, self.use_feedforward, self.delays, self.valve = config, use_feedforward, delays, valve
        self.plate_only = plate_only
        self._hysteresis = (
            HysteresisCompensator(valve, params.valve_gains, params.valve_time_constant)
            if max(valve.hysteresis) > 0 else None
        )
        self._touch, self._imu, self._references = _Samples(), _Samples(), _Samples()
        self._touching = False
        self._reference: tuple[float, np.ndarray] | None = None
        self._conflicts: tuple[int, list[str]] = (0, [])  # failsafe.publisher_faults of the graph
        half = min(params.plate_width, params.plate_length) / 2
        if not config.reference_edge_margin < half:
            raise ValueError(
                f"failsafe.reference_edge_margin must be below half the plate ({half} m), "
                f"got {config.reference_edge_margin}"
            )
        self.reference_limits = failsafe.ReferenceLimits.of(params, config)
        self._reference_map = _reference_map(
            _taylor(np.linspace(0.0, config.reference_timeout, REFERENCE_CHECKS)), feedforward
        )
        self._applied = np.zeros(2)  # [V off neutral] command held since the last period
        self._history: deque[tuple[float, np.ndarray]] = deque(maxlen=64)  # (since [s], applied), newest first
        self._running_since: float | None = None  # estimator start time; None while reset
        self._restart_reason = "estimator settling"
        self._last_step: float | None = None
        self._outage_since: float | None = None  # start of the current fault, None while healthy

    # Samples ------------------------------------------------------------------------

    # Every input waits in ``received`` until the next period checks its stamp against
    # the clock (:meth:`_accept`): the receiver's time, in both directions.

    def touchscreen(self, x_stamp: float, y_stamp: float, touching: bool, x: float, y: float) -> None:
        if self.plate_only:  # the plate's model has no ball to fuse them into
            return
        self._touch.received.append((max(x_stamp, y_stamp), (x_stamp, y_stamp, touching, x, y)))

    def imu(self, stamp: float, gyro, accel) -> None:
        """``gyro`` [rad/s] and ``accel`` [m/s^2]: (x, y, z) in the IMU frame (REP-103)."""
        self._imu.received.append((stamp, (stamp, gyro, accel)))

    def reference(self, stamp: float, derivatives: np.ndarray) -> None:
        """Set-point for ``stamp``: (ORDER+1, 2) position and its derivatives up to the snap."""
        self._references.received.append((stamp, (stamp, derivatives)))

    def set_publisher_counts(self, counts: dict[str, int]) -> None:
        """Publishers per topic that a rig has one of (from the graph): failsafe.publisher_faults."""
        self._conflicts = failsafe.publisher_faults(counts)

    @property
    def refusals(self) -> dict[str, Refusals]:
        """Inputs refused so far, by input."""
        return {"touchscreen": self._touch.refusals, "imu": self._imu.refusals, "reference": self._references.refusals}

    def _accept(self, now: float) -> None:
        """Take the inputs received since the last period whose stamps (and set-points) pass."""
        f = self.config
        for samples, take, what, limit, name in (
            (self._touch, self._take_touch, "touchscreen sample", f.touchscreen_timeout, "touchscreen_timeout"),
            (self._imu, self._take_imu, "IMU sample", f.imu_timeout, "imu_timeout"),
            (self._references, self._take_reference, "reference", f.reference_timeout, "reference_timeout"),
        ):
            # In stamp order: a repeated first sample may come after the next one it precedes.
            for stamp, arguments in sorted(samples.received, key=lambda received: received[0]):
                refusal = check_age(what, now - stamp, limit, f"failsafe.{name}")
                if refusal is None:
                    reason = take(*arguments)
                    if reason is None:
                        samples.refused = None
                        continue
                    refusal = Refusal(INFEASIBLE, reason)
                samples.refused = samples.refusals.add(refusal).reason
            samples.received.clear()

    def _take_touch(self, x_stamp: float, y_stamp: float, touching: bool, x: float, y: float) -> None:
        if self._touch.taken(max(x_stamp, y_stamp)):
            return
        self._touching = bool(touching)
        self._touch.last_stamp = max(x_stamp, y_stamp)
        self._touch.finite = not touching or (math.isfinite(x) and math.isfinite(y))
        if touching and self._touch.finite:
            lag = self.delays.sensor
            self._touch.pending += [(x_stamp - lag, "touch_x", x), (y_stamp - lag, "touch_y", y)]

    def _take_imu(self, stamp: float, gyro, accel) -> None:
        if self._imu.taken(stamp):
            return
        values = (("gyro_x", gyro[0]), ("gyro_y", gyro[1]), ("accel_x", accel[0]), ("accel_y", accel[1]))
        self._imu.last_stamp = stamp
        self._imu.finite = all(math.isfinite(v) for v in (*gyro, *accel))
        if self._imu.finite:
            # The sensor's low-pass filter shows the plate as it was about imu_delay earlier.
            seen = stamp - self.estimator.config.imu_delay - self.delays.sensor
            self._imu.pending += [(seen, name, value) for name, value in values]

    def _take_reference(self, stamp: float, derivatives) -> str | None:
        """Use the set-point unless it asks more than the rig can give over the time it may be
        carried forward (then the reason); a non-finite one is taken, and faults in :meth:`step`."""
        d = np.asarray(derivatives, dtype=float).reshape(ORDER + 1, 2)
        if np.all(np.isfinite(d)):
            reason = failsafe.reference_refusal(self._reference_map @ d.ravel(), self.reference_limits)
            if reason is not None:
                return reason
        if self._reference is None or stamp >= self._reference[0]:
            self._reference = (stamp, d)
        return None

    @property
    def design(self) -> LqrDesign:
        """The LQR design of the law in use (its gain, model and period)."""
        return self.law.design

    def set_law(self, law: ControlLaw) -> None:
        self.law = law

    # One period -----------------------------------------------------------------------

    def step(self, now: float) -> Command:
        dt = 0.0 if self._last_step is None else now - self._last_step
        self._last_step = now
        self._accept(now)
        derivatives = self._reference_at(now)
        faults, reasons = failsafe.assess(
            now,
            self.config,
            failsafe.SensorView(self._touch.last_stamp, self._touch.finite, self._touch.refused),
            failsafe.SensorView(self._imu.last_stamp, self._imu.finite, self._imu.refused),
            self._touching,
            bool(np.all(np.isfinite(derivatives))),
            touch_needed=not self.plate_only,
        )
        faults, reasons = faults | self._conflicts[0], reasons + self._conflicts[1]
        if faults:
            if self._outage_since is None:
                self._outage_since = now
            coasting = now - self._outage_since <= MAX_COAST
            if self._running_since is None or faults & RESTART_FAULTS or not coasting:
                return self._neutral(now, faults, reasons)
            return self._hold_neutral(dt, faults, reasons)
        self._outage_since = None
        if self._running_since is None:
            self._running_since, self._restart_reason = now, "estimator settling"
        else:
            self._predict(now - dt, now)
        jump = self._fuse(now)
        if jump is not None:
            self._running_since, self._restart_reason = now, jump
            self.law.reset()
        estimate = self.estimator.x
        bad, reasons = failsafe.estimate_faults(estimate, self.params.plate_width / 2, self.params.plate_length / 2)
        if bad:
            return self._neutral(now, bad, reasons)
        acting = now + self.delays.command  # when this period's command takes effect
        x_ref, u_ff = self._reference_state(self._reference_at(acting))
        if now - self._running_since < self.config.warmup:
            return self._command(np.zeros(2), failsafe.MODE_WAITING, 0, self._restart_reason, x_ref)
        state = self.estimator.predicted(self._held(now, acting)[::-1]) if self.delays.command else estimate
        law_input = LawInput(state, x_ref, u_ff, self._applied.copy(), self._preview(acting))
        output = self.law.command(law_input)
        opening = output.u if self._hysteresis is None else self._hysteresis.opening(acting, output.u)
        message = "" if self._reference_fresh(now) else "reference stale: holding its last position"
        return self._command(output.u, failsafe.MODE_ACTIVE, 0, message, x_ref, output, opening)

    def _fuse(self, now: float) -> str | None:
        """Fuse the pending samples; on a touchscreen jump restart the estimator and say why."""
        samples = [
            (name, value, max(0.0, now - stamp))
            for pending in (self._touch.pending, self._imu.pending)
            for stamp, name, value in pending
            if now - stamp <= self.estimator.max_age
        ]
        self._touch.pending.clear()
        self._imu.pending.clear()
        if not samples:
            return None
        inputs = self._held(now - max(age for _, _, age in samples), now)
        jumped = self.estimator.update(samples, inputs, (self.config.position_jump, JUMP_SIGMAS))
        if not jumped:
            return None
        self.estimator.reset()
        self.estimator.update(samples, inputs)
        name, value = jumped[0]
        return f"estimator restarted: the touchscreen {name[-1]} jumped to {value:.3f} m"

    def _held(self, start: float, end: float) -> list[tuple[float, np.ndarray]]:
        """The commands acting on the valves over [start, end], newest first, as (duration,
        u): each one from its period plus the command delay; neutral before the first."""
        inputs, cursor = [], end
        for since, u in self._history:
            acts = since + self.delays.command
            if acts < cursor:
                inputs.append((cursor - max(acts, start), u))
                cursor = acts
            if acts <= start:
                break
        if cursor > start:
            inputs.append((cursor - start, np.zeros(2)))
        return inputs

    def _predict(self, start: float, end: float) -> None:
        """The estimator from ``start`` to ``end`` with the commands acting meanwhile."""
        for duration, u in reversed(self._held(start, end)):
            self.estimator.predict(duration, u)

    def _reference_fresh(self, now: float) -> bool:
        return self._reference is None or now - self._reference[0] <= self.config.reference_timeout

    def _reference_at(self, now):
        """The set-point carried forward to ``now`` (Taylor series); held still once stale.

        ``now`` may be an array of times (shape (n,)): then (n, ORDER+1, 2), for the preview.
        """
        now = np.asarray(now, dtype=float)
        if self._reference is None:
            return np.zeros((*now.shape, ORDER + 1, 2))
        stamp, d = self._reference
        held = np.zeros_like(d)
        held[0] = d[0]
        # derivative k at now: sum over j >= k of d[j] h^(j-k) / (j-k)!
        carried = _taylor(now - stamp) @ d
        fresh = (now - stamp <= self.config.reference_timeout)[..., None, None]
        return np.where(fresh, carried, held)

    def _preview(self, now: float):
        """The reference over a horizon from ``now``, carried forward as in :meth:`_reference_at`."""

        def preview(offsets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            return self._reference_state(self._reference_at(now + np.asarray(offsets, dtype=float)))

        return preview

    def _reference_state(self, derivatives: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(x_ref, u_ff) for ``derivatives`` (..., ORDER+1, 2), with the learnt disturbances compensated."""
        shift, u_shift = self.estimator.compensation()
        if self.plate_only:  # the plate level, whatever the set-point
            return np.zeros((*derivatives.shape[:-2], self.estimator.x.size)), np.zeros((*derivatives.shape[:-2], 2))
        if self.use_feedforward:
            x_ref, u_ff = self.feedforward.reference(derivatives)
            return x_ref + shift, u_ff + u_shift
        x_ref = np.zeros((*derivatives.shape[:-2], self.estimator.x.size)) + shift
        x_ref[..., list(POSITION_STATES)] += derivatives[..., 0, :]
        return x_ref, np.zeros((*derivatives.shape[:-2], 2)) + u_shift

    def _hold_neutral(self, dt: float, faults: int, reasons: list[str]) -> Command:
        """Valves neutral through a sensor outage; the estimator keeps predicting from the
        commands applied, so the loop resumes without a restart when fresh data returns."""
        self._predict(self._last_step - dt, self._last_step)
        return self._command(np.zeros(2), failsafe.MODE_FAILSAFE, faults, "; ".join(reasons), None)

    def _neutral(self, now: float, faults: int, reasons: list[str]) -> Command:
        """Valves neutral, estimator reset; it restarts (with a warm-up) once the faults clear."""
        self.estimator.reset()
        self.law.reset()
        self._running_since = None
        for samples in (self._touch, self._imu):
            samples.pending.clear()
        waiting = (self._touch.last_stamp is None and not self.plate_only) or self._imu.last_stamp is None
        mode = failsafe.MODE_WAITING if waiting else failsafe.MODE_FAILSAFE
        return self._command(np.zeros(2), mode, faults, "; ".join(reasons), None)

    def _command(self, u, mode, faults, message, x_ref, law=None, opening=None) -> Command:
        """``u`` [V off neutral], within the valves' range, drives the estimator (its model has
        neither dead band nor hysteresis); the valves get ``opening`` (default: u) compensated."""
        p = self.params
        low, high = p.valve_min_voltage - p.valve_neutral_voltage, p.valve_max_voltage - p.valve_neutral_voltage
        self._applied = np.clip(u, low, high)
        opening = self._applied if opening is None else opening
        sent = self.valve.voltage(opening)
        if self._hysteresis is not None:
            self._hysteresis.sent(self._last_step + self.delays.command, np.clip(opening, low, high))
        self._history.appendleft((self._last_step, self._applied.copy()))
        return Command(
            voltage=p.valve_neutral_voltage + np.clip(sent, low, high),
            saturated=(sent < low) | (sent > high),
            mode=mode,
            faults=faults,
            message=message,
            estimate=None if x_ref is None else self.estimator.x,  # a fresh array
            reference_state=x_ref,
            law=law,
        )
