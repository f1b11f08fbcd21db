"""The firmware rig: the firmware's binary in simavr on the plant model, with UART0 on a
pty for the real driver node, publishing ``/clock`` from the simulated time.

    python tests/firmware_rig.py --link /tmp/pamplate-mega --seconds 3 --report out.json

Every 5 ms of simulated time (:data:`PERIOD_US`, the controller's period): the plant
(pamplate_sim's model and sensor models, config/plant.yaml and config/simulator.yaml)
gives its touchscreen reading, which becomes the contact point of the harness's
resistor-model screen, and its IMU reading, the MPU6050's registers; the firmware runs
the period in lock-step; the plant runs it with the valve voltages of the firmware's
Timer1 compare registers (those at the start for 1 ms, then those 1 ms in, when a
command written at the start has arrived); the bytes the firmware sent go to the pty,
the bytes the driver wrote go to its receive line. Then ``/clock`` moves to the new time, paced by
firmware_pacing.Pacing (the driver has published the samples, the controller's command
of a period due has reached the firmware). Opening the pty resets the board, as DTR
does on the Mega. The ball rests at the centre until the controller is active and the
reference node's set-points arrive; then it is placed at ``--ball`` and the run lasts
``--seconds`` more. The report (JSON) is how well it was balanced and how fast it ran.

:func:`run_graph` starts the rig, the driver, the controller and the reference node
(all ``use_sim_time``) as ``ros2 run`` would and returns the report.
"""

from __future__ import annotations

import argparse
import json
import os
import select
import subprocess
import sys
import time
import tty
from pathlib import Path

import numpy as np
import pamplate_topics as topics
import rclpy
import rclpy.executors
from builtin_interfaces.msg import Time
from pamplate_sim.emulated_arduino import default_rig

sys.path.insert(0, str(Path(__file__).resolve().parent))

import firmware_board as fb  # noqa: E402
from firmware_pacing import DELIVERY, Pacing, balance  # noqa: E402
from ros_processes import CONFIG, isolated_env, start, stop  # noqa: E402

from pamplate_driver import protocol as p  # noqa: E402
from pamplate_msgs.msg import ControllerStatus  # noqa: E402

PERIOD_US = 5000  # simulated time per step (/clock), the controller's period (config/controller.yaml)
FIRST_US = 1000  # the valves read back this far into a step (X_TO_Y_US: where Rig.read leaves the plant)
VALVE_PINS = 0x60  # PB5 (OC1A), PB6 (OC1B) in DDRB
CONTACT_OHM = 400.0  # a ball's contact resistance between the plates
TAIL = 1.0  # [s] judged at the end of the run
#: The driver's wall-clock link timeouts are no use on simulated time (the rig may wait
#: seconds for a loaded controller): a silence only ends the run when it lasts this long.
DRIVER_PARAMS = ("serial.silence_timeout:=30.0", "realtime_priority:=0")


class Rig:
    def __init__(self, built: fb.Build, link: Path, ball: tuple[float, float], seconds: float, seed: int,
                 timeout: float) -> None:
        self.ball, self.seconds = ball, seconds
        self.plant = default_rig(seed, str(CONFIG / "plant.yaml"), str(CONFIG / "simulator.yaml"))
        self.plant.place_ball(0.0, 0.0)
        self.pacing = Pacing(timeout)
        self.board = fb.Board(built)
        rclpy.init()
        self.node = rclpy.create_node("firmware_rig")
        self.clock = self.node.create_publisher(topics.CLOCK.type, topics.CLOCK.name, topics.CLOCK.qos)
        self.status = self.touch = None
        sub = self.node.create_subscription
        sub(topics.VALVE_COMMAND.type, topics.VALVE_COMMAND.name,
            lambda m: self.pacing.command_published(_seconds(m.header.stamp), m.sequence), topics.VALVE_COMMAND.qos)
        sub(topics.REFERENCE.type, topics.REFERENCE.name,
            lambda m: self.pacing.reference_published(_seconds(m.header.stamp)), topics.REFERENCE.qos)
        sub(topics.TOUCHSCREEN.type, topics.TOUCHSCREEN.name,
            self._on_touch, topics.TOUCHSCREEN.qos)
        sub(topics.CONTROLLER_STATUS.type, topics.CONTROLLER_STATUS.name, self._on_status, topics.CONTROLLER_STATUS.qos)
        self.executor = rclpy.executors.SingleThreadedExecutor()
        self.executor.add_node(self.node)
        self.link = link
        self._open_pty()
        self.out_decoder, self.in_decoder = p.StreamDecoder(), p.StreamDecoder()
        self.to_board = b""
        self.valves = _volts(self.board.pwm())

    def _on_status(self, msg) -> None:
        self.status = msg

    def _on_touch(self, msg) -> None:
        self.touch = msg
        self.pacing.published(msg.x_raw, msg.y_raw, msg.pressure_raw)

    def _open_pty(self) -> None:
        self.master, slave = os.openpty()
        tty.setraw(slave)
        name = os.ttyname(slave)
        os.close(slave)  # the driver opens it; POLLHUP on the master tells whether it has
        os.set_blocking(self.master, False)
        self.poll = select.poll()
        self.poll.register(self.master, select.POLLIN)
        tmp = self.link.with_name(self.link.name + ".new")
        tmp.unlink(missing_ok=True)
        tmp.symlink_to(name)
        tmp.replace(self.link)
        self.port_open = False

    def close(self) -> None:
        self.link.unlink(missing_ok=True)
        os.close(self.master)
        self.board.close()
        self.node.destroy_node()
        rclpy.shutdown()

    # The pty ---------------------------------------------------------------------------

    def service_pty(self, timeout: float) -> None:
        """Read what the driver wrote; a port that was just opened resets the board (DTR)."""
        events = dict(self.poll.poll(timeout * 1000)).get(self.master, 0)
        port_open = not events & select.POLLHUP
        if port_open and not self.port_open:
            self.board.reset()
            self.out_decoder.reset()
        self.port_open = port_open
        if events & select.POLLIN:
            try:
                data = os.read(self.master, 4096)
            except OSError:
                data = b""
            self.to_board += data
            for _, frame in self.in_decoder.feed(data):
                if isinstance(frame, p.Command):
                    self.pacing.command_on_wire(frame.command_sequence)
        elif not port_open:
            time.sleep(min(timeout, 0.005))  # POLLHUP stays set while nobody listens: do not spin

    def write_pty(self, data: bytes) -> None:
        if not self.port_open:
            return  # nobody listening: the bytes are lost, as with no USB host
        try:
            os.write(self.master, data)
        except (BlockingIOError, OSError):
            return
        for _, frame in self.out_decoder.feed(data):
            if isinstance(frame, p.Sensor):
                self.pacing.written(frame.x_raw, frame.y_raw, frame.pressure_raw)

    def spin(self, timeout: float = 0.0) -> None:
        self.executor.spin_once(timeout_sec=timeout)
        self.service_pty(0.0)

    # Stepping --------------------------------------------------------------------------

    def step(self) -> None:
        """One control period of plant and firmware; /clock at its end once the samples are published."""
        # The plant's touchscreen reading (X now, Y 1 ms later) and IMU reading hold for the period;
        # the valves: the compare registers at its start for 1 ms (a command written at the start
        # takes 0.8 ms to arrive), then those 1 ms in.
        x_raw, y_raw, pressure, gyro, accel = self.plant.read(self.valves, PERIOD_US * 1e-6)
        touching = pressure > self.plant.touch.config.touch_threshold_counts
        touch = f"touch {x_raw / 1023} {y_raw / 1023} {CONTACT_OHM}" if touching else "touch 0.5 0.5 -1"
        lines = [touch, f"mpu {' '.join(str(v) for v in (*accel, *gyro))}"]
        if self.to_board:
            lines.append(f"send {self.to_board.hex()}")
            self.to_board = b""
        *_, first, pwm_first, rest, pwm = self.board.ask_many(
            [*lines, f"run {FIRST_US}", "pwm", f"run {PERIOD_US - FIRST_US}", "pwm"])
        self.plant.plant.advance(_volts(pwm_first), (PERIOD_US - FIRST_US) * 1e-6)
        self.valves = _volts(pwm)
        self.write_pty(self.board.ran(first) + self.board.ran(rest))
        self._wait(DELIVERY, lambda: self.pacing.undelivered == 0)
        t = self.board.time_us * 1e-6
        self.clock.publish(topics.CLOCK.type(clock=_stamp(t)))
        while (what := self.pacing.blocked(t)) is not None:
            self._wait(what, lambda w=what: self.pacing.blocked(t) != w)
        self.pacing.going_on(t)

    def _wait(self, what: str, done) -> None:
        since = time.monotonic()
        while not done():
            if time.monotonic() - since > self.pacing.limit(what):
                self.pacing.give_up(what, self.board.time_us * 1e-6)
                return
            self.spin(0.001)

    def run(self) -> dict[str, float]:
        while not self.port_open:  # time starts when the driver opens the port (its DTR reset)
            self.spin(0.01)
        wall_start, sim_start = time.monotonic(), self.board.time_us * 1e-6
        placed_at, distances, said = None, [], 0.0
        while True:
            self.step()
            self.spin()
            t = self.board.time_us * 1e-6
            if time.monotonic() - said > 5.0:
                said = time.monotonic()
                print(f"t = {t:.3f} s simulated, {said - wall_start:.0f} s wall, lock-step {self.pacing.lockstep}, "
                      f"{self.pacing.answers} answers, {self.pacing.stalls} stalls, {self.pacing.deliveries_late} "
                      f"late samples; ball at {self.plant.plant.state[0][[0, 2]]} m, touchscreen message "
                      f"{(self.touch.touching, self.touch.x_raw, self.touch.y_raw) if self.touch else None}; "
                      f"controller: {(self.status.mode, self.status.message) if self.status else None}", flush=True)
            if not self.pacing.lockstep:  # the graph is starting: no faster than real time
                ahead = (t - sim_start) - (time.monotonic() - wall_start)
                if ahead > 0:
                    time.sleep(ahead)
            if placed_at is None:
                if self.plant.plant.left_plate[0]:
                    raise RuntimeError(f"the ball left the plate at t = {t:.3f} s, before the run")
                ready = self.status is not None and self.status.mode == ControllerStatus.MODE_ACTIVE
                if ready and self.pacing.lockstep and self.pacing.reference.period is not None:
                    self.plant.place_ball(*self.ball)
                    placed_at, run_wall = t, time.monotonic()
                    resets, stalls, unanswered = self.board.resets, self.pacing.stalls, self.pacing.unanswered
                continue
            state = self.plant.plant.state[0]
            distances.append(np.hypot(state[0], state[2]))
            if self.plant.plant.left_plate[0] or t - placed_at >= self.seconds:
                break
        wall = time.monotonic() - run_wall
        simulated = t - placed_at
        return {
            "simulated [s]": simulated, "wall [s]": wall, "speed (simulated / wall)": simulated / wall,
            "start-up, simulated [s]": placed_at - sim_start,
            **balance(np.array(distances), PERIOD_US * 1e-6, TAIL),
            "left the plate": float(bool(self.plant.plant.left_plate[0])),
            "board resets during the run": float(self.board.resets - resets),
            "controller periods answered": float(self.pacing.answers),
            "periods gone on without their command on the wire": float(self.pacing.unanswered - unanswered),
            "stalls during the run (controller did not answer)": float(self.pacing.stalls - stalls),
            "stalls before the run": float(stalls),
            "set-points late": float(self.pacing.references_late),
            "samples not published in time": float(self.pacing.deliveries_late),
        }


def _volts(pwm: dict[str, float]) -> np.ndarray:
    """The valve voltages of Timer1's compare registers (0-10 V on 8000 steps). While the pins
    are inputs (the reset until setup(), a bootloader), neutral: the valves' air is off until the
    board drives them (docs/driver.md)."""
    if int(float(pwm["ddrb"])) & VALVE_PINS != VALVE_PINS:
        return np.full((1, 2), 5.0)
    return np.array([[float(pwm["ocr1a"]), float(pwm["ocr1b"])]]) * 10.0 / fb.PWM_STEPS


def _stamp(t: float) -> Time:
    ns = round(t * 1e9)
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def _seconds(stamp) -> float:
    return stamp.sec + stamp.nanosec * 1e-9


def run_graph(tmp: Path, seconds: float, ball: tuple[float, float] = (0.036, 0.0), seed: int = 1,
              timeout: float = 600.0, domain: int | None = None) -> tuple[dict[str, float], dict[str, Path]]:
    """Rig, driver, controller and reference as processes on their own ROS domain; the
    rig's report and the logs. ``timeout`` [s] wall for the whole run."""
    env = isolated_env(domain)
    link, report = tmp / "ttyMEGA", tmp / "rig.json"
    logs = {name: tmp / f"{name}.log" for name in ("rig", "driver", "controller", "reference")}
    built = fb.built()
    with open(logs["rig"], "wb") as log:
        rig = subprocess.Popen([sys.executable, __file__, "--elf", str(built.elf), "--harness", str(built.harness),
                                "--link", str(link), "--seconds", str(seconds),
                                "--ball", *map(str, ball), "--seed", str(seed), "--report", str(report)],
                               env=env, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
    sim = ("--ros-args", "-p", "use_sim_time:=true")
    processes = [
        start("pamplate_driver", "driver", *sim, "-p", f"serial.port:={link}",
              *(a for param in DRIVER_PARAMS for a in ("-p", param)), env=env, log=logs["driver"]),
        start("pamplate_control", "controller", *sim, "-p", "realtime_priority:=0", env=env, log=logs["controller"]),
        start("pamplate_control", "reference", *sim, env=env, log=logs["reference"]),
    ]
    try:
        rig.wait(timeout)
    except subprocess.TimeoutExpired:
        pass
    finally:
        codes = [stop(process) for process in (rig, *processes)]
    if not report.exists():
        raise RuntimeError(f"no report (exit codes {codes}):\n" + "\n".join(
            f"--- {name}\n{path.read_text()[-3000:]}" for name, path in logs.items()))
    return json.loads(report.read_text()), logs


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--link", type=Path, required=True, help="symlink to create for the pty")
    parser.add_argument("--elf", type=Path, help="the firmware (default: built from firmware/)")
    parser.add_argument("--harness", type=Path, help="pamplate_board (default: built from firmware/simavr)")
    parser.add_argument("--seconds", type=float, default=3.0, help="simulated time after the ball is placed")
    parser.add_argument("--ball", type=float, nargs=2, default=(0.036, 0.0), metavar=("X", "Y"), help="[m]")
    parser.add_argument("--seed", type=int, default=1, help="sensor noise seed")
    parser.add_argument("--timeout", type=float, default=10.0, help="[s] wall: wait for a controller command")
    parser.add_argument("--report", type=Path, required=True, help="JSON file for the result")
    args = parser.parse_args()
    built = fb.Build(args.elf, args.harness) if args.elf and args.harness else fb.built()
    rig = Rig(built, args.link, tuple(args.ball), args.seconds, args.seed, args.timeout)
    try:
        result = rig.run()
    finally:
        rig.close()
    args.report.write_text(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
