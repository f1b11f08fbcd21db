"""Identification experiments on the batch simulator, for the identification tests (no ROS).

:func:`excited_run` runs the controller with its PRBS excitation (controller.yaml
``excitation.*``) against a plant that is not its design model, and keeps what a recorder
would: every command with its stamp, every IMU and touchscreen reading with its stamp.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
import yaml
from pamplate_control.closed_loop import Delay, RigRun, run_rig
from pamplate_control.config import ControllerConfig, load_controller_config
from pamplate_control.excitation import ExcitationConfig
from pamplate_control.identification import Recording
from pamplate_sim.effects import PlantEffects
from pamplate_sim.plant import PlantParams, load_plant_params
from pamplate_sim.randomize import sample_plants
from pamplate_sim.sensors import ImuConfig, load_sensor_configs
from ros_processes import CONFIG

NOMINAL = load_plant_params(CONFIG / "plant.yaml")
TOUCH, IMU = load_sensor_configs(CONFIG / "simulator.yaml")
CONTROLLER = load_controller_config(CONFIG / "controller.yaml")
#: The excitation the identification scenarios use (config/experiments.yaml).
EXCITATION = ExcitationConfig(amplitude=0.1, bit_period=0.02, start=0.5, levels=1)
#: config/muscle_spring.yaml's plant values: the spring the randomised plants' experiments are designed on.
SPRING_OVERLAY = yaml.safe_load((CONFIG / "muscle_spring.yaml").read_text())["/**"]["ros__parameters"]["plant"]
#: [s] the command delay the controller assumes while the identification runs: a guess.
GUESSED_DELAY = 0.01


@dataclass(frozen=True)
class TruePlant:
    """What the identification should find: one randomised plant and its sensors."""

    params: PlantParams
    level_offset: np.ndarray  # (2,) [rad]
    command_delay: float  # [s]
    gyro_bias: np.ndarray  # (3,) [rad/s] of angular_velocity x, y, z

    @property
    def imu(self) -> ImuConfig:
        return replace(IMU, gyro_bias=tuple(self.gyro_bias))

    @property
    def effects(self) -> PlantEffects:
        return PlantEffects(level_offset=self.level_offset[:, None])


def random_plant(seed: int) -> TruePlant:
    """Every plant.yaml parameter within +-20 %, a level offset within +-1 deg, 5-20 ms of
    command delay (pamplate_sim.randomize), and a gyro bias within +-0.3 deg/s."""
    plants = sample_plants(NOMINAL, 1, seed)
    rng = np.random.default_rng(seed + 1000)
    bias = np.append(rng.uniform(-0.005, 0.005, 2), 0.0)
    return TruePlant(plants.params[0], plants.effects.level_offset[:, 0], float(plants.command_delay[0]), bias)


def controller(excitation: ExcitationConfig = EXCITATION, delay: float = 0.0, mode: str = "ball") -> ControllerConfig:
    return replace(CONTROLLER, excitation=excitation, delay=replace(CONTROLLER.delay, command=delay), mode=mode)


@dataclass(frozen=True)
class Recorded:
    run: RigRun
    recording: Recording
    touch_x_times: np.ndarray  # [s] the X instants (the Recording has the Y stamps, as the node's header)


def excited_run(plant: TruePlant, duration: float, seed: int = 0, design: PlantParams = NOMINAL,
                excitation: ExcitationConfig = EXCITATION, ball: bool = True) -> Recorded:
    """The controller designed on ``design``, excited, holding the ball at the centre of ``plant``;
    ``ball=False``: ``plant`` without a ball, the controller holding the plate level (``mode: plate``)."""
    return excited_runs([plant.params], plant.effects, Delay(plant.command_delay), duration, seed, design,
                        excitation, ball, plant.imu)[0]


def excited_runs(params: list[PlantParams], effects: PlantEffects | None, command_delay: Delay, duration: float,
                 seed: int = 0, design: PlantParams = NOMINAL, excitation: ExcitationConfig = EXCITATION,
                 ball: bool = True, imu_config: ImuConfig = IMU) -> list[Recorded]:
    """:func:`excited_run` for N plants in one batch (``effects`` of (2, N) arrays): one
    Recorded per plant, its run the batch's."""
    touch: list = []
    imu: list = []

    def observe(kind, t, reading):
        (touch if kind == "touch" else imu).append((t, reading))

    x0 = np.zeros((len(params), 10))
    config = controller(excitation, GUESSED_DELAY, "ball" if ball else "plate")
    run = run_rig(design, config, TOUCH, imu_config, x0, duration, seed=seed, plant_params=params,
                  command_delay=command_delay, effects=effects, observe=observe, ball=ball)
    x_times = np.array([t for t, _ in touch])
    imu_t = np.array([t for t, _ in imu])
    return [Recorded(run, Recording(
        valve_t=run.t, valve=run.voltages[:, i],
        imu_t=imu_t,
        gyro=np.array([r.gyro[i] for _, r in imu]), accel=np.array([r.accel[i] for _, r in imu]),
        touch_t=x_times + TOUCH.x_to_y_delay,
        touch=np.array([[r.x[i], r.y[i]] for _, r in touch]),
        touching=np.array([bool(r.touching[i]) for _, r in touch])), x_times) for i in range(len(params))]


#: [s] of each settling run: from 10 cm the ball settles in 1.1-1.5 s.
SETTLE_RUN = 3.0


def settle_and_rms(params: PlantParams, config: ControllerConfig, plant: TruePlant, seed: int = 0):
    """(ball lost, settling time from a 10 cm placement to within 5 mm of where the ball ends
    (its mean over the last second: an unknown level offset moves it off the centre), RMS
    distance from the centre over the whole run). Each run_rig builds its controller: at load 20
    the Kalman filter's tables took 25-30 s of it (cProfile: scipy's expm), so the runs are short."""
    x0 = np.zeros(10)
    x0[0], x0[2] = 0.1, -0.05
    run = run_rig(params, config, TOUCH, plant.imu, x0[None], SETTLE_RUN, seed=seed,
                  plant_params=[plant.params], command_delay=Delay(plant.command_delay), effects=plant.effects)
    xy = run.states[:, 0][:, [0, 2]]
    end = xy[run.t >= run.t[-1] - 1.0].mean(axis=0)
    outside = np.flatnonzero(np.hypot(*(xy - end).T) > 0.005)
    settled = 0.0 if not len(outside) else run.t[outside[-1] + 1] if outside[-1] + 1 < len(run.t) else math.inf
    return bool(run.left_plate[0]), settled, float(np.sqrt(np.mean(np.sum(xy**2, axis=1))))


def write_bag(recorded: Recorded, path, t0_ns: int = 1_800_000_000 * 10**9):
    """The run's commands and sensor readings as a bag, written the way the recorder writes one
    (rclpy messages serialized, pamplate_bringup.bag_writer.BagWriter)."""
    import pamplate_topics as topics
    from builtin_interfaces.msg import Time
    from pamplate_bringup.bag_writer import BagWriter, offered_qos, typestore_with
    from pamplate_bringup.recorder_node import type_name
    from rclpy.serialization import serialize_message
    from ros_processes import share
    from sensor_msgs.msg import Imu
    from std_msgs.msg import Header

    from pamplate_msgs.msg import Touchscreen, ValveCommand

    def stamp(t: float) -> Time:
        ns = t0_ns + round(t * 1e9)
        return Time(sec=ns // 10**9, nanosec=ns % 10**9)

    rec = recorded.recording
    messages = []
    for k, t in enumerate(rec.valve_t):
        messages.append((t, topics.VALVE_COMMAND, ValveCommand(
            header=Header(stamp=stamp(t)), valve_x=float(rec.valve[k, 0]), valve_y=float(rec.valve[k, 1]),
            sequence=k)))
    for k, t in enumerate(rec.imu_t):
        msg = Imu(header=Header(stamp=stamp(t), frame_id="imu"))
        msg.angular_velocity.x, msg.angular_velocity.y, msg.angular_velocity.z = map(float, rec.gyro[k])
        msg.linear_acceleration.x, msg.linear_acceleration.y, msg.linear_acceleration.z = map(float, rec.accel[k])
        messages.append((t, topics.IMU, msg))
    for k, t in enumerate(rec.touch_t):
        touching = bool(rec.touching[k])
        messages.append((t, topics.TOUCHSCREEN, Touchscreen(
            header=Header(stamp=stamp(t)), x_stamp=stamp(recorded.touch_x_times[k]), y_stamp=stamp(t),
            touching=touching, x=float(rec.touch[k, 0]) if touching else float("nan"),
            y=float(rec.touch[k, 1]) if touching else float("nan"))))
    messages.sort(key=lambda m: m[0])
    store = typestore_with([("pamplate_msgs", share("pamplate_msgs") / "msg")])
    writer = BagWriter(path, store)
    used = {m[1].name: m[1] for m in messages}
    connections = {name: writer.add_topic("/" + name, type_name(t.type), [offered_qos(t.qos)])
                   for name, t in used.items()}
    for t, topic, msg in messages:
        writer.write(connections[topic.name], t0_ns + round(t * 1e9), serialize_message(msg))
    writer.close()
    return path
