"""Closed loop through the firmware's binary in simavr, on simulated time.

The plant and sensor models of pamplate_sim (config/plant.yaml, config/simulator.yaml)
feed the simavr harness every 5 ms: the ball's touchscreen reading becomes the contact
point of the resistor-model screen (so the firmware's ADC path measures it again), the
IMU model's raw gyro and accelerometer become the MPU6050's registers, and the
firmware's Timer1 compare registers become the valve voltages the plant sees. On top
run the driver's own decoding and calibration (protocol.StreamDecoder, the calibration
of config/driver.yaml) and the controller's ControlLoop with the centre as reference,
so everything but the ROS transport is the real code. The ball starts 36 mm off centre.

With ``--ros`` the same loop runs through the real nodes instead: the firmware rig
(tests/firmware_rig.py: firmware, plant and /clock, UART0 on a pty), the driver node on
that pty, the controller and the reference node, all on simulated time
(docs/firmware.md, "Closed loop through the nodes").

Run:  source scripts/env.sh && python bench/bench_firmware.py [--seconds 6] [--seed 1] [--ros]
It prints how fast the simulation ran (simulated / wall time; depends on the machine's
load, printed with it) and whether the ball is balanced.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

import firmware_board as fb  # noqa: E402
from firmware_pacing import balance  # noqa: E402
from pamplate_control.config import build_loop, load_controller_config  # noqa: E402
from pamplate_control.trajectories import Center  # noqa: E402
from pamplate_driver.calibration import ImuCalibration, TouchscreenCalibration  # noqa: E402
from pamplate_runtime.params_files import node_key  # noqa: E402
from pamplate_sim.emulated_arduino import default_rig  # noqa: E402

from pamplate_driver import protocol as p  # noqa: E402

PERIOD_US = 5000
CONTACT_OHM = 400.0  # a ball's contact resistance between the plates
START = (0.036, 0.0)  # [m]


def calibrations() -> tuple[TouchscreenCalibration, ImuCalibration]:
    values = yaml.safe_load((ROOT / "config" / "driver.yaml").read_text())[node_key("driver")]["ros__parameters"]
    return TouchscreenCalibration.from_mapping(values["touchscreen"]), ImuCalibration.from_mapping(values["imu"])


def run(seconds: float, seed: int) -> dict[str, float]:
    rig = default_rig(seed)
    rig.place_ball(*START)
    loop = build_loop(rig.params, load_controller_config(ROOT / "config" / "controller.yaml"))
    touch_cal, imu_cal = calibrations()
    reference = Center()
    distances, lost, wall_start = [], 0, time.monotonic()
    with fb.Board(fb.built()) as board:
        board.until(lambda seen: fb.of_type(seen, p.Sensor), 20_000)
        board.send_frame(p.Config(100, touch_cal.pressure_threshold))
        sim_start = board.time_us
        while board.time_us - sim_start < seconds * 1e6:
            pwm = board.pwm()
            valves = np.array([[pwm["ocr1a"], pwm["ocr1b"]]]) * 10.0 / fb.PWM_STEPS  # [V at the valve]
            x_raw, y_raw, pressure, gyro, accel = rig.cycle(valves, PERIOD_US * 1e-6)
            if pressure >= touch_cal.pressure_threshold:
                board.touch(x_raw / 1023, y_raw / 1023, CONTACT_OHM)
            else:
                board.lift()
            board.mpu(tuple(accel), tuple(gyro))
            for _, frame in board.frames(PERIOD_US):
                if isinstance(frame, p.Sensor):
                    x, y = touch_cal.to_metres(frame.x_raw, frame.y_raw)
                    loop.touchscreen(frame.x_time_us * 1e-6, frame.y_time_us * 1e-6, frame.touching, x, y)
                    if frame.imu_valid:
                        loop.imu(frame.imu_time_us * 1e-6, imu_cal.angular_velocity(
                            (frame.gyro_x, frame.gyro_y, frame.gyro_z)), imu_cal.linear_acceleration(
                            (frame.accel_x, frame.accel_y, frame.accel_z)))
            now = board.time_us * 1e-6
            loop.reference(now, reference.sample(now))
            command = loop.step(now)
            mv = [int(min(max(v * 1000, 0), 10000)) for v in command.voltage]
            board.send_frame(p.Command(mv[0], mv[1], len(distances)))
            state = rig.plant.state[0]
            distances.append(math.hypot(state[0], state[2]))
            lost += bool(rig.plant.left_plate[0])
        resets = board.resets
    wall = time.monotonic() - wall_start
    return {
        "simulated [s]": seconds, "wall [s]": wall, "speed (simulated / wall)": seconds / wall,
        **balance(np.array(distances), PERIOD_US * 1e-6, 3.0),
        "left the plate": float(lost > 0), "board resets": float(resets - 1),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=6.0, help="simulated time")
    parser.add_argument("--seed", type=int, default=1, help="sensor noise seed")
    parser.add_argument("--ros", action="store_true", help="through the driver, controller and reference nodes")
    args = parser.parse_args()
    load = os.getloadavg()
    if args.ros:
        from firmware_rig import run_graph

        with tempfile.TemporaryDirectory(prefix="pamplate-firmware-rig-") as tmp:
            result, _ = run_graph(Path(tmp), args.seconds, seed=args.seed)
        title = "closed loop through the firmware in simavr and the ROS nodes"
    else:
        result, title = run(args.seconds, args.seed), "closed loop through the firmware in simavr"
    print(f"| {title} | |\n| --- | --- |")
    for name, value in result.items():
        print(f"| {name} | {value:.3f} |")
    print(f"| load average (1 min) at the start / end | {load[0]:.1f} / {os.getloadavg()[0]:.1f} |")


if __name__ == "__main__":
    main()
