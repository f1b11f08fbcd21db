"""The simulated rig (no ROS): one plant, its sensors on their own clocks, the valve command.

:meth:`SimulatedRig.advance_to` integrates the plant up to a time and returns the
sensor samples that fell due on the way, in time order, each computed from the plant
state at its own instant: a touchscreen cycle k samples X at k/rate and Y
``x_to_y_delay`` later; the IMU samples at j/rate. The valve command is held from the
instant it arrives for ``command_timeout`` seconds, then the valves go neutral (as the
firmware's watchdog does). The simulator node only turns these into messages.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from pamplate_runtime.config import check_values, doc, from_mapping
from pamplate_runtime.stamps import NON_FINITE, Refusal, Refusals, check_command

from pamplate_sim.batch import MAX_STEP, BatchPlant
from pamplate_sim.effects import PlantEffects
from pamplate_sim.plant import STATE_SIZE, PlantParams
from pamplate_sim.sensors import ImuConfig, ImuModel, ImuReading, TouchReading, TouchscreenConfig, TouchscreenModel


@dataclass(frozen=True)
class SimulatorConfig:
    """The simulator node's own parameters (sensors: touchscreen.*, imu.*; physics: plant.*)."""

    real_time_factor: float = field(
        metadata=doc(
            "-", "simulated s per wall s; 1 = real time, 0 = as fast as possible; != 1 publishes /clock", read_only=True
        )
    )
    integration_step: float = field(metadata=doc("s", "largest RK4 step, at most 5 ms", read_only=True))
    command_timeout: float = field(metadata=doc("s", "a valve command is held this long, then valves neutral"))
    command_max_age: float = field(
        metadata=doc("s", "refuse valve commands stamped longer ago than this (the driver's commands.max_age)")
    )
    diagnostics_period: float = field(metadata=doc("s", "simulated time between /diagnostics messages"))
    seed: int = field(metadata=doc("-", "noise seed; -1 draws a fresh one", read_only=True))
    randomize_seed: int = field(
        metadata=doc("-", "-1: the plant of plant.*; >= 0: a plant drawn with this seed around plant.* "
                     "(pamplate_sim.randomize: every parameter within +-20 %, the effects at realistic levels), "
                     "named in the log and in /diagnostics", read_only=True)
    )
    ball: bool = field(
        metadata=doc("-", "false: no ball on the plate (the plate-only identification experiment): the plant "
                     "without the ball's terms, the touchscreen reports no touch, place_ball and push are refused",
                     read_only=True)
    )
    initial_x: float = field(metadata=doc("m", "ball x after start-up and sim/reset"))
    initial_y: float = field(metadata=doc("m", "ball y after start-up and sim/reset"))
    paused: bool = field(
        metadata=doc("-", "time stands still: nothing integrated or published (the launcher starts paused and "
                     "resumes once every node is up, so start-up work never competes with the balancing)"),
    )
    lockstep: bool = field(
        metadata=doc("-", "advance one lockstep_period at a time, each only once the controller's valve command "
                     "for it arrived (publishes /clock; real_time_factor is not used)", read_only=True)
    )
    lockstep_period: float = field(
        metadata=doc("s", "lock-step: the controller's period (1 / its rate)", read_only=True)
    )
    lockstep_timeout: float = field(
        metadata=doc("s", "lock-step: longest wall-clock wait for the controller's command; then the stall is "
                     "logged and simulated time goes on without it")
    )

    def __post_init__(self) -> None:
        check_values(
            "",
            self,
            positive=("integration_step", "command_timeout", "command_max_age", "diagnostics_period",
                      "lockstep_period", "lockstep_timeout"),
            non_negative=("real_time_factor",),
        )
        if self.integration_step > MAX_STEP:
            raise ValueError(f"integration_step must be at most {MAX_STEP} s, got {self.integration_step}")
        for name in ("seed", "randomize_seed"):
            if getattr(self, name) < -1:
                raise ValueError(f"{name} must be -1 or >= 0, got {getattr(self, name)}")

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any]) -> SimulatorConfig:
        return from_mapping(cls, "", values)

    @property
    def publishes_clock(self) -> bool:
        return self.lockstep or self.real_time_factor != 1.0


#: Why the ball services refuse on a plate without a ball.
NO_BALL = "no ball on this plate (simulator parameter ball: false)"

#: [m/s] fastest ball the services set: twice what rolling the whole 0.36 m plate down at
#: 0.2 rad gives (about 1 m/s). Faster is a throw, not a push, and leaves the plate at once.
MAX_BALL_SPEED = 2.0


@dataclass(frozen=True)
class TouchSample:
    x_time: float  # [s] simulated time of the X sample
    y_time: float  # [s] of the Y sample (and the pressure)
    reading: TouchReading  # one plant: arrays of length 1


@dataclass(frozen=True)
class ImuSample:
    time: float  # [s]
    reading: ImuReading  # (1, 3) arrays
    state: np.ndarray  # (10,) true plant state at that instant
    at_end_stop: np.ndarray  # (2,) bool: the plate met its end stop (theta_x, theta_y) since the last sample


class SimulatedRig:
    """One plant with a touchscreen, an IMU and a held valve command; times in simulated seconds."""

    def __init__(
        self,
        params: PlantParams,
        touch: TouchscreenConfig,
        imu: ImuConfig,
        config: SimulatorConfig,
        rng: np.random.Generator,
        effects: PlantEffects | None = None,
    ):
        self.config = config
        self.plant = BatchPlant(params, np.zeros((1, STATE_SIZE)), dt=config.integration_step, effects=effects,
                                ball=config.ball)
        self.touchscreen = TouchscreenModel(touch, params, rng, nonlinearity=_sensor_effect(effects, "touch"),
                                            ball=config.ball)
        self.imu = ImuModel(imu, params, rng, gyro_scale=_sensor_effect(effects, "gyro"))
        self._end_stop_steps_seen = np.zeros(2, dtype=np.int64)
        self._touch_cycle = 0
        self._imu_index = 0
        self._x_state: np.ndarray | None = None  # state at the pending cycle's X instant
        self._command = self.neutral
        self._command_time = -math.inf
        self.commands_accepted = 0
        self.refusals = Refusals()  # valve commands refused, by kind
        self.diverged: str | None = None  # why the integration stopped giving finite states
        error = self.reset()
        if error:
            raise ValueError(f"initial_x, initial_y: {error}")

    # Parameters ----------------------------------------------------------------------

    @property
    def params(self) -> PlantParams:
        return self.plant.params

    @property
    def neutral(self) -> np.ndarray:
        return np.full(2, self.plant.params.valve_neutral_voltage)

    @property
    def effects(self) -> PlantEffects | None:
        return self.plant.effects

    def set_params(self, params: PlantParams, effects: PlantEffects | None = None) -> None:
        """New physics from now on (the state is kept); ``effects`` as in the constructor."""
        self.plant.set_model(params, effects)
        self.touchscreen = TouchscreenModel(
            self.touchscreen.config, params, self.touchscreen.rng, nonlinearity=_sensor_effect(effects, "touch"),
            ball=self.config.ball,
        )
        self.imu.params = params
        self.imu.set_gyro_scale(_sensor_effect(effects, "gyro"))

    def set_sensor_configs(self, touch: TouchscreenConfig | None = None, imu: ImuConfig | None = None) -> None:
        if touch is not None:
            self.touchscreen.config = touch
        if imu is not None:
            self.imu = ImuModel(imu, self.params, self.imu.rng, gyro_scale=_sensor_effect(self.effects, "gyro"))

    # Time and the valve command ------------------------------------------------------

    @property
    def time(self) -> float:
        return self.plant.t

    @property
    def state(self) -> np.ndarray:
        """True state (10,) now (a copy)."""
        return self.plant.state[0].copy()

    @property
    def ball_on_plate(self) -> bool:
        return not bool(self.plant.left_plate[0])

    def receive(self, valve_x: float, valve_y: float, sequence: int, stamp_ns: int, now_ns: int) -> Refusal | None:
        """A ValveCommand stamped ``stamp_ns``, at ``now_ns`` on the same clock: taken from now
        on, or refused by the driver's rule (non-finite, older than command_max_age, ahead)."""
        refusal = check_command(
            valve_x, valve_y, sequence, stamp_ns, now_ns, self.config.command_max_age, "command_max_age"
        )
        if refusal is not None:
            return self.refusals.add(refusal)
        self.command(np.array([valve_x, valve_y]))
        return None

    @property
    def commands_rejected(self) -> int:
        return self.refusals.total

    def command(self, u: np.ndarray) -> bool:
        """Take valve voltages u (2,) [V] from now on; a non-finite one is refused (False)."""
        u = np.asarray(u, dtype=float)
        if u.shape != (2,) or not np.all(np.isfinite(u)):
            self.refusals.add(Refusal(NON_FINITE, f"valve command {u} is not finite"))
            return False
        self._command = u.copy()
        self._command_time = self.time
        self.commands_accepted += 1
        return True

    @property
    def command_age(self) -> float:
        """Simulated seconds since the last accepted command (inf before the first)."""
        return self.time - self._command_time

    @property
    def command_stale(self) -> bool:
        return self.command_age > self.config.command_timeout

    @property
    def applied_input(self) -> np.ndarray:
        """Valve voltages acting on the plant now: the held command, or neutral once stale."""
        return self.neutral if self.command_stale else self._command

    def next_sample_time(self) -> float:
        """Simulated time of the next sensor sample."""
        return min(self._next_touch_time(), self._imu_time(self._imu_index))

    def advance_to(self, t_end: float) -> list[TouchSample | ImuSample]:
        """Integrate to ``t_end`` (s); returns the samples due up to it, oldest first."""
        samples = self.samples_until(t_end)
        self._integrate_to(t_end)
        return samples

    def samples_until(self, t_end: float) -> list[TouchSample | ImuSample]:
        """The samples due up to ``t_end``, integrating only as far as the last of them.

        The real-time simulator polls with this: between samples nothing needs the
        state, so the plant takes one RK4 step per interval between events (samples
        and command changes) instead of one per poll.
        """
        samples: list[TouchSample | ImuSample] = []
        while True:
            t_touch, t_imu = self._next_touch_time(), self._imu_time(self._imu_index)
            t_next = min(t_touch, t_imu)
            if t_next > t_end + 1e-12:
                break
            self._integrate_to(t_next)
            sample = self._touch_event(t_touch) if t_touch <= t_imu else self._imu_event(t_imu)
            if sample is not None and self._publishable(sample):
                samples.append(sample)
        return samples

    def _publishable(self, sample: TouchSample | ImuSample) -> bool:
        """A sample from a state that went non-finite, or to a pressure difference the model
        holds at its limit (twice it: only a diverging integration gets there), is not
        published: the sensors go silent (the controller's fail-safe sees stale data) and
        ``diverged`` says why."""
        if isinstance(sample, TouchSample):
            r = sample.reading
            values = [r.x, r.y] if r.touching[0] else []
        else:
            values = [sample.reading.gyro, sample.reading.accel, sample.state]
        finite = all(np.isfinite(v).all() for v in (self.plant.state, *values))  # .all(): np.all's overhead
        possible = (np.abs(self.plant.state[:, 8:10]) <= 2 * self.params.pressure_difference_limit).all()
        if finite and possible and self.diverged is None:
            return True
        if self.diverged is None:
            self.diverged = (
                f"the integration diverged at t = {self.time:.3f} s (plant.valve_time_constant against "
                f"integration_step?): sensors silent until sim/reset or sim/place_ball"
            )
        return False

    def _integrate_to(self, t: float) -> None:
        # Split at the instant a held command runs out, so neutral starts on time.
        expiry = self._command_time + self.config.command_timeout
        if self.time < expiry < t:
            self.plant.advance(self._command[None], expiry - self.time)
        if t > self.time:
            self.plant.advance(self.applied_input[None], t - self.time)

    def _next_touch_time(self) -> float:
        start = self._touch_cycle / self.touchscreen.config.rate
        return start if self._x_state is None else start + self.touchscreen.config.x_to_y_delay

    def _imu_time(self, index: int) -> float:
        return index / self.imu.config.rate

    def _touch_event(self, t: float) -> TouchSample | None:
        if self._x_state is None:
            self._x_state = self.plant.state.copy()
            return None
        x_time = self._touch_cycle / self.touchscreen.config.rate
        reading = self.touchscreen.sample(self._x_state, self.plant.state)
        self._x_state = None
        self._touch_cycle += 1
        return TouchSample(x_time, t, reading)

    def _imu_event(self, t: float) -> ImuSample:
        state_dot = self.plant.state_derivative(self.applied_input[None])
        reading = self.imu.sample(self.plant.state, state_dot, 1.0 / self.imu.config.rate)
        self._imu_index += 1
        steps = self.plant.end_stop_steps[:, 0].copy()
        at_end_stop = steps > self._end_stop_steps_seen
        self._end_stop_steps_seen = steps
        return ImuSample(t, reading, self.state, at_end_stop)

    # The hand of God (services) --------------------------------------------------------

    def push(self, dx: float, dy: float, dvx: float, dvy: float) -> str | None:
        """Displace and/or kick the ball now; returns why not, or None when done."""
        values = np.array([dx, dy, dvx, dvy], dtype=float)
        if not self.config.ball:
            return NO_BALL
        if not np.all(np.isfinite(values)):
            return "push values must be finite"
        if not self.ball_on_plate or self.diverged:
            return "the ball has left the plate (or the integration diverged): call sim/place_ball or sim/reset"
        state = self.state
        state[[0, 2, 1, 3]] += values
        if not self._on_plate(state[0], state[2]):
            return f"the push would put the ball off the plate at ({state[0]:.3f}, {state[2]:.3f}) m"
        too_fast = _too_fast(state[1], state[3])
        if too_fast:
            return f"the push would {too_fast}"
        self.plant.set_state(state, which=0)
        return None

    @property
    def sample_grid(self) -> float:
        """[s] the shortest time after which both sensors' sample instants repeat, 0 if over 1 s:
        real time may slip by a multiple of it and every stamp stays on its sensor's grid."""
        grid = math.lcm(*(round(1e9 / rate) for rate in (self.touchscreen.config.rate, self.imu.config.rate)))
        return grid * 1e-9 if grid <= 10**9 else 0.0

    def place_ball(self, x: float, y: float, vx: float, vy: float) -> str | None:
        """Level, neutral plate at rest with the ball at (x, y) moving at (vx, vy)."""
        values = np.array([x, y, vx, vy], dtype=float)
        if not self.config.ball:
            return NO_BALL
        if not np.all(np.isfinite(values)):
            return "position and velocity must be finite"
        if not self._on_plate(x, y):
            w, length = self.params.plate_width, self.params.plate_length
            return f"({x}, {y}) m is off the plate (|x| <= {w / 2}, |y| <= {length / 2})"
        too_fast = _too_fast(vx, vy)
        if too_fast:
            return f"placing would {too_fast}"
        state = np.zeros(STATE_SIZE)
        state[[0, 2, 1, 3]] = values
        self._start(state)
        return None

    def _start(self, state: np.ndarray) -> None:
        """The plant in ``state`` from now on, the sensors' filters restarted."""
        self.plant.set_state(state, which=0)
        self.diverged = None
        self.imu.reset()
        if self._x_state is not None:  # a cycle half read before the jump is dropped
            self._x_state = None
            self._touch_cycle += 1

    def reset(self) -> str | None:
        """Initial ball position (without a ball: none), level neutral plate, valve command
        forgotten; None when done."""
        self._command, self._command_time = self.neutral, -math.inf
        if not self.config.ball:
            self._start(np.zeros(STATE_SIZE))
            return None
        return self.place_ball(self.config.initial_x, self.config.initial_y, 0.0, 0.0)

    def _on_plate(self, x: float, y: float) -> bool:
        return abs(x) <= self.params.plate_width / 2 and abs(y) <= self.params.plate_length / 2


def _sensor_effect(effects: PlantEffects | None, sensor: str):
    """The touchscreen's bow or the gyro's scale error of ``effects`` (0 without)."""
    if effects is None:
        return 0.0
    return effects.touch_nonlinearity if sensor == "touch" else effects.gyro_scale


def _too_fast(vx: float, vy: float) -> str | None:
    speed = math.hypot(vx, vy)
    return f"give the ball {speed:.3g} m/s, above {MAX_BALL_SPEED} m/s" if speed > MAX_BALL_SPEED else None
