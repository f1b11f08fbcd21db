"""The controller against the nonlinear batch simulator, with the sensor models in the loop.

No ROS here; the closed-loop tests and ``bench/bench_control.py`` use it. Events run
in time order like on the rig: each touchscreen cycle samples X, then Y
``x_to_y_delay`` later; the IMU samples at its own rate (with its low-pass, bias,
noise and quantization); the controller steps at its rate, offset by ``control_phase``
from the sensors, so samples arrive between periods with their own stamps. The
command takes effect at once (a real transport adds well under a period).
"""

from __future__ import annotations

import functools
import heapq
import itertools
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from pamplate_sim.batch import BatchPlant
from pamplate_sim.effects import PlantEffects
from pamplate_sim.plant import PlantParams
from pamplate_sim.sensors import ImuConfig, ImuModel, TouchscreenConfig, TouchscreenModel

from pamplate_control.config import ControllerConfig, build_loop
from pamplate_control.trajectories import Center, Trajectory


@dataclass(frozen=True)
class Delay:
    """A transport delay [s]: ``base`` (a number or one per plant) plus uniform [0, ``jitter``)."""

    base: float | np.ndarray = 0.0
    jitter: float | np.ndarray = 0.0

    def draw(self, rng: np.random.Generator, n: int) -> np.ndarray:
        jitter = np.broadcast_to(self.jitter, (n,))
        return np.broadcast_to(self.base, (n,)) + (rng.random(n) * jitter if np.any(jitter) else 0.0)


@dataclass(frozen=True)
class RigRun:
    """One sample per control period: ``t[k]``, true ``states[k]`` (N, 10), commands from then on."""

    t: np.ndarray  # (K,) [s]
    states: np.ndarray  # (K, N, 10)
    estimates: np.ndarray  # (K, N, 10), NaN while the estimator is reset
    gyro_biases: np.ndarray  # (K, N, 2) [rad/s] the estimator's gyro bias (angular_velocity.x, .y)
    references: np.ndarray  # (K, N, 2) [m] reference ball position
    voltages: np.ndarray  # (K, N, 2) [V]
    modes: np.ndarray  # (K, N) int
    faults: np.ndarray  # (K, N) int
    left_plate: np.ndarray  # (N,) bool
    touched_end_stop: np.ndarray  # (N,) bool, the plate met its mechanical limit
    compute_time: np.ndarray  # (K, N) [s] wall time of each ControlLoop.step


def run_rig(
    params: PlantParams,
    config: ControllerConfig | Sequence[ControllerConfig],
    touchscreen: TouchscreenConfig,
    imu: ImuConfig,
    x0: np.ndarray,
    duration: float,
    trajectory: Trajectory | Sequence[Trajectory] | None = None,
    seed: int = 0,
    control_phase: float = 2e-3,
    disturb: Callable[[float, BatchPlant], None] | None = None,
    plant_params: Sequence[PlantParams] | None = None,
    command_delay: float | Delay = 0.0,
    sensor_delay: float | Delay = 0.0,
    stall: tuple[float, float] | None = None,
    command_timeout: float = 0.05,
    effects: PlantEffects | None = None,
    observe: Callable[[str, float, object], None] | None = None,
    ball: bool = True,
    designs: Sequence[PlantParams] | None = None,
) -> RigRun:
    """Run N copies of the rig from states ``x0`` (N, 10) for ``duration`` seconds.

    ``trajectory`` (one, or one per plant; default the centre) feeds the reference every period, as the
    reference node would; ``disturb(t, plant)`` is called before each control step and
    may change the plant's state (a push, a lifted ball). ``plant_params`` (one per
    plant) makes the simulated plants differ from ``params``, which the controller uses.
    ``config`` is one controller for every plant or one per plant (a controller told each
    plant's own delay), all at one period; ``designs`` (one per plant) gives each plant's
    controller its own design model in place of ``params`` (parameters identified on it).
    ``command_delay`` [s] is the time from a control step to its command acting, and
    ``sensor_delay`` [s] from a sample's instant to the controller having it (transport).
    ``stall`` = (start, length) [s]: the plant's process stops for that long (a starved
    simulator, a busy driver): the samples of the gap reach the controller at its end,
    all at once with their own stamps, and the commands sent meanwhile act only then.
    A command older than ``command_timeout`` [s] gives way to neutral, as the
    simulator and the driver's host watchdog do. ``ball=False``: plates without a ball
    (:class:`pamplate_sim.batch.BatchPlant`), the touchscreen never touched.
    """
    x0 = np.atleast_2d(np.asarray(x0, dtype=float))
    n = x0.shape[0]
    trajectory = Center() if trajectory is None else trajectory
    trajectories = [trajectory] * n if isinstance(trajectory, Trajectory) else list(trajectory)
    rng = np.random.default_rng(seed)
    plant = BatchPlant(params if plant_params is None else plant_params, x0, effects=effects, ball=ball)
    bow, scale = (0.0, 0.0) if effects is None else (effects.touch_nonlinearity, effects.gyro_scale)
    screen = TouchscreenModel(touchscreen, params, rng, n, nonlinearity=bow, ball=ball)
    gyro = ImuModel(imu, params, rng, n, gyro_scale=scale)
    command_delay, sensor_delay = (d if isinstance(d, Delay) else Delay(d) for d in (command_delay, sensor_delay))
    configs = [config] * n if isinstance(config, ControllerConfig) else list(config)
    if len(configs) != n or len({c.period for c in configs}) != 1:
        raise ValueError(f"need one controller config or {n} at one period, got {len(configs)}")
    designs = [params] * n if designs is None else list(designs)
    if len(designs) != n:
        raise ValueError(f"need {n} designs, one per plant, got {len(designs)}")
    loops = [build_loop(design, c) for design, c in zip(designs, configs, strict=True)]
    neutral = np.full((n, 2), params.valve_neutral_voltage)
    u = neutral.copy()
    commanded_at = np.zeros(n)  # [s] when the command in u arrived
    sent_at = np.full(n, -np.inf)  # [s] the control step of the command in u
    screen_period, imu_period = 1.0 / touchscreen.rate, 1.0 / imu.rate
    next_x, next_imu, next_control = 0.0, 0.0, control_phase
    in_flight: list[tuple[float, int, Callable[[], None]]] = []  # heap: (time, order, delivery)
    order = itertools.count()

    def deliver(t_now: float, delay: Delay, action: Callable[[np.ndarray], None]) -> None:
        """``action(plants)`` once each plant's drawn delay has passed (all together if equal)."""
        arrival = t_now + delay.draw(rng, n)
        if stall is not None:
            stalled = (stall[0] <= arrival) & (arrival < stall[0] + stall[1])
            arrival = np.where(stalled, stall[0] + stall[1], arrival)
        for when in np.unique(arrival):
            plants = np.flatnonzero(arrival == when)
            if when > t_now:
                heapq.heappush(in_flight, (when, next(order), functools.partial(action, plants)))
            else:
                action(plants)

    def apply(step: float, command: np.ndarray, plants: np.ndarray) -> None:
        newer = plants[sent_at[plants] < step]
        u[newer], commanded_at[newer], sent_at[newer] = command[newer], plant.t, step

    def feed_touch(x_time, y_time, reading, plants):
        for i in plants:
            loops[i].touchscreen(x_time, y_time, bool(reading.touching[i]), reading.x[i], reading.y[i])

    def feed_imu(t_sample, reading, plants):
        for i in plants:
            loops[i].imu(t_sample, reading.gyro[i], reading.accel[i])

    def held() -> np.ndarray:
        return np.where((plant.t < commanded_at + command_timeout)[:, None], u, neutral)

    pending_x: tuple[float, np.ndarray] | None = None
    last_imu: float | None = None
    log: dict[str, list] = {k: [] for k in ("t", "s", "e", "b", "r", "v", "m", "f", "c")}
    end = duration + control_phase
    while True:
        next_y = pending_x[0] + touchscreen.x_to_y_delay if pending_x else np.inf
        next_delivery = in_flight[0][0] if in_flight else np.inf
        t = min(next_x, next_y, next_imu, next_control, next_delivery)
        if t > end:
            break
        expiry = commanded_at + command_timeout
        for cut in np.unique(expiry[(plant.t < expiry) & (expiry < t)]):
            plant.advance(held(), cut - plant.t)
        plant.advance(held(), max(0.0, t - plant.t))
        if t == next_delivery:
            heapq.heappop(in_flight)[2]()
        elif t == next_x:
            pending_x = (t, plant.state.copy())
            next_x += screen_period
        elif t == next_y:
            reading = screen.sample(pending_x[1], plant.state.copy())
            if observe is not None:
                observe("touch", pending_x[0], reading)
            deliver(t, sensor_delay, functools.partial(feed_touch, pending_x[0], t, reading))
            pending_x = None
        elif t == next_imu:
            reading = gyro.sample(plant.state.copy(), plant.state_derivative(held()), t - (last_imu or t))
            if observe is not None:
                observe("imu", t, reading)
            deliver(t, sensor_delay, functools.partial(feed_imu, t, reading))
            last_imu = t
            next_imu += imu_period
        else:
            if disturb is not None:
                disturb(t, plant)
            row = {k: [] for k in log if k != "t"}
            commanded = u.copy()
            for i, loop in enumerate(loops):
                loop.reference(t, trajectories[i].sample(t))
                started = time.perf_counter()
                command = loop.step(t)
                row["c"].append(time.perf_counter() - started)
                commanded[i] = command.voltage
                row["e"].append(command.estimate if command.estimate is not None else np.full(10, np.nan))
                row["b"].append(loop.estimator.gyro_bias)
                row["r"].append(trajectories[i].sample(t)[0])
                row["v"].append(command.voltage)
                row["m"].append(command.mode)
                row["f"].append(command.faults)
            row["s"] = plant.state.copy()
            deliver(t, command_delay, functools.partial(apply, t, commanded))
            log["t"].append(t)
            for k, v in row.items():
                log[k].append(np.array(v))
            next_control += configs[0].period
    return RigRun(
        t=np.array(log["t"]),
        states=np.array(log["s"]),
        estimates=np.array(log["e"]),
        gyro_biases=np.array(log["b"]),
        references=np.array(log["r"]),
        voltages=np.array(log["v"]),
        modes=np.array(log["m"]),
        faults=np.array(log["f"]),
        left_plate=plant.left_plate.copy(),
        touched_end_stop=plant.touched_end_stop.copy(),
        compute_time=np.array(log["c"]),
    )
