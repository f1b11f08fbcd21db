"""One controller period: fuse the new samples, check for faults, compute the valve command.

No ROS here: the controller node feeds it messages converted to floats (times in
seconds on the node's clock) and publishes what :meth:`ControlLoop.step` returns; the
closed-loop tests and the benchmark drive the very same object against the batch
simulator. The law (:mod:`pamplate_control.law`: LQR, u = u_ff - K (x_hat - x_ref), or
MPC) gives the voltage off neutral; the loop adds the neutral voltage and clips it to
the valve range. The applied (clipped) voltage drives the estimator's prediction.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np
from pamplate_sim.plant import PlantParams

from pamplate_control import failsafe
from pamplate_control.estimator import KalmanEstimator
from pamplate_control.feedforward import ORDER, POSITION_STATES, Feedforward
from pamplate_control.law import ControlLaw, LawInput, LawOutput
from pamplate_control.lqr import LqrDesign

#: A touchscreen innovation beyond this many predicted standard deviations (and the
#: configured distance) is a jump, not noise.
JUMP_SIGMAS = 10.0

#: Faults after which the estimate means nothing any more: the estimator restarts. A stale
#: sensor alone does not: the model carries the estimate through the gap.
RESTART_FAULTS = failsafe.FAULT_BALL_LIFTED | failsafe.FAULT_NON_FINITE
#: [s] longest sensor outage the estimate is carried through before it restarts.
MAX_COAST = 0.5

# The reference's Taylor series as a matrix: entry (k, j) is h^(j-k) / (j-k)! for j >= k.
_row, _column = np.indices((ORDER + 1, ORDER + 1))
_TAYLOR_ORDER = np.maximum(_column - _row, 0)
_TAYLOR_FACTORIAL = np.array([[math.factorial(n) for n in row] for row in _TAYLOR_ORDER], dtype=float)
_TAYLOR_UPPER = (_column >= _row).astype(float)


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
    pending: list = field(default_factory=list)  # (stamp, measurement name, value)
    last_stamp: float | None = None
    finite: bool = True


class ControlLoop:
    def __init__(
        self,
        params: PlantParams,
        law: ControlLaw,
        estimator: KalmanEstimator,
        feedforward: Feedforward,
        config: failsafe.FailsafeConfig,
        use_feedforward: bool = True,
    ):
        self.params, self.law, self.estimator, self.feedforward = params, law, estimator, feedforward
        self.config, self.use_feedforward = config, use_feedforward
        self._touch, self._imu = _Samples(), _Samples()
        self._touching = False
        self._reference: tuple[float, np.ndarray] | None = None
        self._applied = np.zeros(2)  # [V off neutral] command held since the last period
        self._history: deque[tuple[float, np.ndarray]] = deque(maxlen=64)  # (since [s], applied), newest first
        self._running_since: float | None = None  # estimator start time; None while reset
        self._restart_reason = "estimator settling"
        self._last_step: float | None = None
        self._outage_since: float | None = None  # start of the current fault, None while healthy

    # Samples ------------------------------------------------------------------------

    def touchscreen(self, x_stamp: float, y_stamp: float, touching: bool, x: float, y: float) -> None:
        self._touching = bool(touching)
        self._touch.last_stamp = max(x_stamp, y_stamp)
        self._touch.finite = not touching or (math.isfinite(x) and math.isfinite(y))
        if touching and self._touch.finite:
            self._touch.pending += [(x_stamp, "touch_x", x), (y_stamp, "touch_y", y)]

    def imu(self, stamp: float, gyro, accel) -> None:
        """``gyro`` [rad/s] and ``accel`` [m/s^2]: (x, y, z) in the IMU frame (REP-103)."""
        values = (("gyro_x", gyro[0]), ("gyro_y", gyro[1]), ("accel_x", accel[0]), ("accel_y", accel[1]))
        self._imu.last_stamp = stamp
        self._imu.finite = all(math.isfinite(v) for v in (*gyro, *accel))
        if self._imu.finite:
            # The sensor's low-pass filter shows the plate as it was about imu_delay earlier.
            seen = stamp - self.estimator.config.imu_delay
            self._imu.pending += [(seen, name, value) for name, value in values]

    def reference(self, stamp: float, derivatives: np.ndarray) -> None:
        """Set-point for ``stamp``: (ORDER+1, 2) position and its derivatives up to the snap."""
        self._reference = (stamp, np.asarray(derivatives, dtype=float).reshape(ORDER + 1, 2))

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
        derivatives = self._reference_at(now)
        faults, reasons = failsafe.assess(
            now,
            self.config,
            failsafe.SensorView(self._touch.last_stamp, self._touch.finite),
            failsafe.SensorView(self._imu.last_stamp, self._imu.finite),
            self._touching,
            bool(np.all(np.isfinite(derivatives))),
        )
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
            self.estimator.predict(dt, self._applied)
        jump = self._fuse(now)
        if jump is not None:
            self._running_since, self._restart_reason = now, jump
            self.law.reset()
        estimate = self.estimator.x
        bad, reasons = failsafe.estimate_faults(estimate, self.params.plate_width / 2, self.params.plate_length / 2)
        if bad:
            return self._neutral(now, bad, reasons)
        x_ref, u_ff = self._reference_state(derivatives)
        if now - self._running_since < self.config.warmup:
            self._applied = np.zeros(2)
            return self._command(self._applied, failsafe.MODE_WAITING, 0, self._restart_reason, x_ref)
        output = self.law.command(LawInput(estimate, x_ref, u_ff, self._applied.copy(), self._preview(now)))
        p = self.params
        voltage = np.clip(p.valve_neutral_voltage + output.u, p.valve_min_voltage, p.valve_max_voltage)
        self._applied = voltage - p.valve_neutral_voltage
        message = "" if self._reference_fresh(now) else "reference stale: holding its last position"
        saturated = voltage != p.valve_neutral_voltage + output.u
        return self._command(self._applied, failsafe.MODE_ACTIVE, 0, message, x_ref, saturated, output)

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
        inputs = self._inputs_over(now, max(age for _, _, age in samples))
        jumped = self.estimator.update(samples, inputs, (self.config.position_jump, JUMP_SIGMAS))
        if not jumped:
            return None
        self.estimator.reset()
        self.estimator.update(samples, inputs)
        name, value = jumped[0]
        return f"estimator restarted: the touchscreen {name[-1]} jumped to {value:.3f} m"

    def _inputs_over(self, now: float, age: float) -> list[tuple[float, np.ndarray]]:
        """The commands held over the last ``age`` seconds, newest first, as (duration, u)."""
        inputs, end = [], now
        for since, u in self._history:
            inputs.append((end - since, u))
            end = since
            if now - since >= age:
                break
        return inputs or [(0.0, self._applied)]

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
        h = np.maximum(0.0, now - stamp)[..., None, None]
        carried = (h**_TAYLOR_ORDER / _TAYLOR_FACTORIAL * _TAYLOR_UPPER) @ d
        fresh = (now - stamp <= self.config.reference_timeout)[..., None, None]
        return np.where(fresh, carried, held)

    def _preview(self, now: float):
        """The reference over a horizon from ``now``, carried forward as in :meth:`_reference_at`."""

        def preview(offsets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            return self._reference_state(self._reference_at(now + np.asarray(offsets, dtype=float)))

        return preview

    def _reference_state(self, derivatives: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(x_ref, u_ff) for ``derivatives`` (..., ORDER+1, 2)."""
        if self.use_feedforward:
            return self.feedforward.reference(derivatives)
        x_ref = np.zeros((*derivatives.shape[:-2], self.estimator.x.size))
        x_ref[..., list(POSITION_STATES)] = derivatives[..., 0, :]
        return x_ref, np.zeros((*derivatives.shape[:-2], 2))

    def _hold_neutral(self, dt: float, faults: int, reasons: list[str]) -> Command:
        """Valves neutral through a sensor outage; the estimator keeps predicting from the
        commands applied, so the loop resumes without a restart when fresh data returns."""
        self.estimator.predict(dt, self._applied)
        self._applied = np.zeros(2)
        return self._command(self._applied, failsafe.MODE_FAILSAFE, faults, "; ".join(reasons), None)

    def _neutral(self, now: float, faults: int, reasons: list[str]) -> Command:
        """Valves neutral, estimator reset; it restarts (with a warm-up) once the faults clear."""
        self.estimator.reset()
        self.law.reset()
        self._running_since = None
        for samples in (self._touch, self._imu):
            samples.pending.clear()
        self._applied = np.zeros(2)
        waiting = self._touch.last_stamp is None or self._imu.last_stamp is None
        mode = failsafe.MODE_WAITING if waiting else failsafe.MODE_FAILSAFE
        return self._command(self._applied, mode, faults, "; ".join(reasons), None)

    def _command(self, applied, mode, faults, message, x_ref, saturated=None, law=None) -> Command:
        self._history.appendleft((self._last_step, applied.copy()))
        return Command(
            voltage=self.params.valve_neutral_voltage + applied,
            saturated=np.zeros(2, bool) if saturated is None else saturated,
            mode=mode,
            faults=faults,
            message=message,
            estimate=None if x_ref is None else self.estimator.x,  # a fresh array
            reference_state=x_ref,
            law=law,
        )
