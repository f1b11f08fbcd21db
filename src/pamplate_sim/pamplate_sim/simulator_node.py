"""The simulator node: stands in for the hardware driver (same topics, types and QoS).

Wiring only; the rig (plant, sensors, command hold) is :mod:`pamplate_sim.rig`.
Real time (``real_time_factor: 1.0``): a 1 ms wall timer publishes the samples that
fell due (so at most ~1 ms after their instant), stamped with wall time; the plant is
integrated only from event to event (samples, command arrivals), one RK4 step each.
A callback catches up at most ``MAX_CATCH_UP``: slower than real time, real time slips.
Any other factor publishes ``/clock`` and stamps with simulated time; 0 runs as fast
as possible: ``main`` alternates one step to the next sample instant (publishing
``/clock`` there: X and IMU at k/200 s, Y 1 ms later) with one executor poll.
Lock-step (``lockstep: true``, :mod:`pamplate_sim.lockstep`): one control period at a
time, each once the controller's command for it arrived; a wall timer only starts the
run and notices a controller that does not answer.
"""

from __future__ import annotations

import math
import time

import numpy as np
import pamplate_topics as topics
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from pamplate_runtime.blocking import BlockedTime
from pamplate_runtime.node_runtime import declare_realtime_parameters, run
from pamplate_runtime.parameters import declare_dataclass_parameters, installed_config, refuse_unless, ros_parameters
from pamplate_runtime.params_files import node_key
from pamplate_runtime.stamps import FUTURE, NON_FINITE, OLD, to_ns
from rclpy.node import Node
from sensor_msgs.msg import Imu
from std_msgs.msg import Header

from pamplate_msgs.msg import PlateState, Touchscreen
from pamplate_sim.effects import PlantEffects
from pamplate_sim.lockstep import FIRST_ANSWER_LOST, NO_CONTROLLER, REFERENCE_LATE, STALL, LockStep, unheard
from pamplate_sim.parameter_ranges import SIMULATOR, VALVE_STEP, check_valve_step
from pamplate_sim.plant import STATE_NAMES, PlantParams
from pamplate_sim.plant_parameters import declare_plant_parameters
from pamplate_sim.randomize import PLANT_STATUS, simulator_plant
from pamplate_sim.rig import ImuSample, SimulatedRig, SimulatorConfig, TouchSample
from pamplate_sim.sensors import ImuConfig, TouchscreenConfig

#: Wall period of the real-time timer [s]: bounds the delay from a sample's instant to its message.
POLL_PERIOD = 1e-3
#: [s] of simulated time one callback may catch up. A simulator slower than real time
#: (a starved CPU, a tiny integration_step) otherwise takes ever longer callbacks that
#: never return to the spin loop: no signal handled, no CPU budget checked.
MAX_CATCH_UP = 0.05
#: Wall period of the lock-step timer [s]: starts the run, checks the wait, repeats ``/clock``.
LOCKSTEP_POLL = 0.02
#: [s] wall: a lock-step wait this long repeats ``/clock`` (a controller that joined late missed it).
CLOCK_REPEAT = 0.1


class SimulatorNode(Node):
    def __init__(self) -> None:
        super().__init__("simulator")
        defaults = ros_parameters(installed_config("pamplate_sim", "simulator.yaml"), node_key("simulator"))
        declare_realtime_parameters(self, defaults)
        own = {k: v for k, v in defaults.items() if k not in ("touchscreen", "imu")}
        self.config = declare_dataclass_parameters(self, "", SimulatorConfig, own, self._on_config, SIMULATOR)
        nominal = declare_plant_parameters(self, on_change=lambda p: self.rig.set_params(*self._take_plant(p)))
        touch = declare_dataclass_parameters(
            self,
            "touchscreen",
            TouchscreenConfig,
            defaults["touchscreen"],
            lambda c: self.rig.set_sensor_configs(touch=c),
            SIMULATOR,
        )
        imu = declare_dataclass_parameters(
            self, "imu", ImuConfig, defaults["imu"], lambda c: self.rig.set_sensor_configs(imu=c), SIMULATOR
        )
        refuse_unless(self, VALVE_STEP, check_valve_step)
        seed = None if self.config.seed < 0 else self.config.seed
        params, effects = self._take_plant(nominal)
        self.rig = SimulatedRig(params, touch, imu, self.config, np.random.default_rng(seed), effects)

        self.touch_pub = self.create_publisher(topics.TOUCHSCREEN.type, topics.TOUCHSCREEN.name, topics.TOUCHSCREEN.qos)
        self.imu_pub = self.create_publisher(topics.IMU.type, topics.IMU.name, topics.IMU.qos)
        self.state_pub = self.create_publisher(topics.STATE_TRUE.type, topics.STATE_TRUE.name, topics.STATE_TRUE.qos)
        self.diag_pub = self.create_publisher(topics.DIAGNOSTICS.type, topics.DIAGNOSTICS.name, topics.DIAGNOSTICS.qos)
        self.clock_pub = (
            self.create_publisher(topics.CLOCK.type, topics.CLOCK.name, topics.CLOCK.qos)
            if self.config.publishes_clock
            else None
        )
        self._command_sub = self.create_subscription(
            topics.VALVE_COMMAND.type, topics.VALVE_COMMAND.name, self._on_command, topics.VALVE_COMMAND.qos
        )
        self.create_service(topics.SIM_PUSH[1], topics.SIM_PUSH[0], self._on_push)
        self.create_service(topics.SIM_PLACE_BALL[1], topics.SIM_PLACE_BALL[0], self._on_place_ball)
        self.create_service(topics.SIM_RESET[1], topics.SIM_RESET[0], self._on_reset)

        self._wall_start = time.monotonic()
        self._stamp_origin_ns = self.get_clock().now().nanoseconds  # real time: simulated t = 0 now
        self._paused_since = self._wall_start if self.config.paused else None
        self._slipped = 0.0  # [s] of simulated time dropped because the simulator fell behind real time
        self._touch_count = self._imu_count = 0
        self._boundary_samples: list = []  # (publisher, message) of the sensors up to the last boundary
        self._diag_window = (0.0, self._wall_start, 0, 0)  # sim time, wall time, touch count, imu count
        self._next_diagnostics = 0.0
        self._publish_blocked = BlockedTime()  # a DDS lock held elsewhere stalls every sample
        self.lockstep = (
            LockStep(self.config.lockstep_period, self.config.lockstep_timeout) if self.config.lockstep else None
        )
        if self.lockstep is not None:
            self.create_timer(LOCKSTEP_POLL, self._on_lockstep_timer)
            self._reference_sub = self.create_subscription(
                topics.REFERENCE.type, topics.REFERENCE.name, self._on_reference, topics.REFERENCE.qos
            )
        elif not self.runs_flat_out:
            self.create_timer(POLL_PERIOD, self._on_timer)
        self.get_logger().info(
            (f"simulating in lock-step with the controller every {self.config.lockstep_period:g} s"
             if self.lockstep else f"simulating at real_time_factor {self.config.real_time_factor}")
            + (", publishing /clock" if self.clock_pub else "")
            + (", paused" if self.config.paused else "")
        )

    def _take_plant(self, nominal: PlantParams) -> tuple[PlantParams, PlantEffects | None]:
        """The plant to simulate around ``nominal`` (randomize_seed), logged and kept for /diagnostics."""
        plant = simulator_plant(nominal, self.config.randomize_seed)
        self.get_logger().info(f"simulating {plant.summary}")
        self._plant_values = [KeyValue(key=k, value=v) for k, v in plant.values.items()]
        self._plant_name = plant.name
        return plant.params, plant.effects

    # Time ------------------------------------------------------------------------------

    def _wall_target(self) -> float:
        now = time.monotonic() if self._paused_since is None else self._paused_since
        target = (now - self._wall_start) * self.config.real_time_factor
        behind = target - self.rig.time - MAX_CATCH_UP
        if behind > 0 and self._paused_since is None:  # real time slips instead, as in a pause
            grid = self.rig.sample_grid  # by whole sample periods: a slip of 11.5 ms put the
            if grid > 0:  # 4 ms IMU stamps 4.29 periods apart (test_configured_rates, idle CI run)
                behind = math.ceil(behind / grid) * grid
            self._stand_still(behind / self.config.real_time_factor)
            self._slipped += behind
            target -= behind
            self.get_logger().warning(
                f"slower than real time: {self._slipped:.3f} s of simulated time dropped so far",
                throttle_duration_sec=1.0,
            )
        return target

    def _stand_still(self, seconds: float) -> None:
        """Simulated time goes on from where it stopped; real-time stamps stay wall time."""
        self._wall_start += seconds
        self._stamp_origin_ns += round(seconds * 1e9)

    def _set_paused(self, paused: bool) -> None:
        if paused and self._paused_since is None:
            self._paused_since = time.monotonic()
        elif not paused and self._paused_since is not None:
            self._stand_still(time.monotonic() - self._paused_since)
            self._paused_since = None
            if self.lockstep is not None:
                self.lockstep.restart_wait(time.monotonic())
        self.get_logger().info("paused" if paused else f"running from t = {self.rig.time:.3f} s")

    def _stamp(self, t: float) -> Time:
        ns = round(t * 1e9) + (0 if self.clock_pub else self._stamp_origin_ns)
        return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)

    def _on_timer(self) -> None:
        if self._paused_since is None:
            self._advance(self._wall_target())

    @property
    def runs_flat_out(self) -> bool:
        """As fast as possible: ``main`` calls :meth:`step` between executor polls."""
        return self.config.real_time_factor == 0.0 and not self.config.lockstep

    def _on_lockstep_timer(self) -> None:
        if self._paused_since is not None:
            return
        lock, wall = self.lockstep, time.monotonic()
        before_first = lock.answers == 0  # the graph query only then
        found = lock.check(wall, before_first and self.count_publishers(self._command_sub.topic_name) > 0)
        if found == NO_CONTROLLER:
            self.get_logger().info(
                f"lock-step: no controller yet (no valve command stamped t = {lock.time:.3f} s): "
                "simulated time goes on with its first command"
            )
        elif found == FIRST_ANSWER_LOST:
            self.get_logger().info(
                f"lock-step: a valve command publisher is on the graph, but no command stamped t = "
                f"{lock.time:.3f} s came within {lock.timeout:g} s (wall): sent before this simulator "
                f"had discovered it? Going on one period ({lock.first_answers_lost} so far)"
            )
        elif found == STALL:
            self.get_logger().warning(
                f"lock-step stall {lock.stalls} at t = {lock.time:.3f} s: no valve command stamped t = "
                f"{lock.time:.3f} s within {lock.timeout:g} s (wall); going on without it (the held command "
                f"runs out, then neutral). Is the controller running, with use_sim_time and rate 1/{lock.period:g} s?"
            )
        elif found == REFERENCE_LATE:
            self.get_logger().info(
                f"lock-step: the reference set-point stamped t = {lock.reference_due_at:.3f} s later than "
                f"{lock.reference_wait:g} s (wall); going on without it "
                f"({lock.references_late} so far)",
                throttle_duration_sec=10.0,
            )
        if lock.waiting:
            if wall - lock.waiting_since > CLOCK_REPEAT:
                self._repeat_boundary()
        elif lock.index > 0 or self._controller_listens():
            self._lockstep_go()

    def _repeat_boundary(self) -> None:
        """For a controller that joined late: ``/clock`` again and, before its first answer, the
        boundary's sensor samples: its readers may have matched this simulator's writers only
        after they were sent (the graph shows this simulator's side of a match, not theirs)."""
        if self.lockstep.answers == 0:
            for publisher, msg in self._boundary_samples:
                publisher.publish(msg)
        self.clock_pub.publish(topics.CLOCK.type(clock=self._stamp(self.rig.time)))

    def _publish_sample(self, publisher, msg) -> None:
        publisher.publish(msg)
        if self.lockstep is not None and self.lockstep.answers == 0:  # _repeat_boundary may send it again
            self._boundary_samples.append((publisher, msg))

    def _controller_listens(self) -> bool:
        """Every valve command publisher subscribes to /clock and the sensor topics (lockstep.unheard)."""
        def nodes(infos):
            return [f"{i.node_namespace.rstrip('/')}/{i.node_name}" for i in infos]

        missing = unheard(
            nodes(self.get_publishers_info_by_topic(self._command_sub.topic_name)),
            {p.topic_name: nodes(self.get_subscriptions_info_by_topic(p.topic_name))
             for p in (self.clock_pub, self.touch_pub, self.imu_pub)},
        )
        if missing:
            self.get_logger().info(f"lock-step: simulated time starts once a controller listens; waiting for "
                                   f"{', '.join(missing)}", throttle_duration_sec=10.0)
        return not missing

    def _lockstep_go(self) -> None:
        """The next control period: integrate to its end, publish, wait for the answer."""
        stream = self.lockstep.reference
        if stream.period is None:  # until it is learnt, wait for set-points if a reference is there
            stream.expected = self.count_publishers(self._reference_sub.topic_name) > 0
        self._advance(self.lockstep.next_boundary(time.monotonic()), integrate=True)

    def step(self) -> None:
        """Advance to the next sample instant (fast mode)."""
        if self._paused_since is None:
            self._advance(self.rig.next_sample_time())

    def _advance(self, t: float, integrate: bool = False) -> None:
        """Publish the samples due by ``t``; ``integrate`` also brings the plant to ``t``
        (a new command acts from then on); otherwise it stops at the last sample."""
        if t < self.rig.time:
            return
        self._boundary_samples.clear()
        for sample in self.rig.advance_to(t) if integrate else self.rig.samples_until(t):
            self._publish_blocked.start()
            if isinstance(sample, TouchSample):
                self._publish_touch(sample)
            else:
                self._publish_imu(sample)
            self._publish_blocked.stop()
        if self.clock_pub is not None:
            self.clock_pub.publish(topics.CLOCK.type(clock=self._stamp(t)))
        if self.rig.time >= self._next_diagnostics:
            self._publish_diagnostics()
            self._next_diagnostics = self.rig.time + self.config.diagnostics_period

    # Publishing ------------------------------------------------------------------------

    def _publish_touch(self, sample: TouchSample) -> None:
        r = sample.reading
        msg = Touchscreen()
        msg.header.stamp = msg.y_stamp = self._stamp(sample.y_time)
        msg.header.frame_id = topics.PLATE_FRAME
        msg.x_stamp = self._stamp(sample.x_time)
        msg.touching = bool(r.touching[0])
        msg.x, msg.y = float(r.x[0]), float(r.y[0])
        msg.x_raw, msg.y_raw, msg.pressure_raw = int(r.x_raw[0]), int(r.y_raw[0]), int(r.pressure_raw[0])
        self._publish_sample(self.touch_pub, msg)
        self._touch_count += 1

    def _publish_imu(self, sample: ImuSample) -> None:
        c = self.rig.imu.config
        msg = Imu()
        msg.header.stamp = self._stamp(sample.time)
        msg.header.frame_id = topics.IMU_FRAME
        msg.orientation_covariance[0] = -1.0  # no orientation estimate
        gx, gy, gz = (float(v) for v in sample.reading.gyro[0])
        ax, ay, az = (float(v) for v in sample.reading.accel[0])
        msg.angular_velocity.x, msg.angular_velocity.y, msg.angular_velocity.z = gx, gy, gz
        msg.linear_acceleration.x, msg.linear_acceleration.y, msg.linear_acceleration.z = ax, ay, az
        for i in (0, 4, 8):
            msg.angular_velocity_covariance[i] = c.gyro_noise_std**2
            msg.linear_acceleration_covariance[i] = c.accel_noise_std**2
        self._publish_sample(self.imu_pub, msg)
        self._imu_count += 1
        state = PlateState()
        state.header = msg.header
        state.header.frame_id = topics.PLATE_FRAME
        for name, value in zip(STATE_NAMES, sample.state, strict=True):
            setattr(state, name, float(value))
        state.at_end_stop_x, state.at_end_stop_y = (bool(v) for v in sample.at_end_stop)
        self.state_pub.publish(state)

    def _publish_diagnostics(self) -> None:
        rig = self.rig
        sim0, wall0, touch0, imu0 = self._diag_window
        wall = time.monotonic()
        span = rig.time - sim0
        status = DiagnosticStatus(name=f"{self.get_name()}: simulated rig", hardware_id="simulator")
        if rig.diverged:
            status.level = DiagnosticStatus.ERROR
            status.message = rig.diverged
        elif not rig.ball_on_plate:
            status.level = DiagnosticStatus.ERROR
            status.message = f"ball left the plate at t = {rig.plant.left_at[0]:.3f} s: sim/reset or sim/place_ball"
        elif rig.command_stale:
            status.level = DiagnosticStatus.WARN
            status.message = "no valve command within command_timeout: valves neutral"
            if rig.refusals.last is not None:
                status.message += f" (last refused: {rig.refusals.last.reason})"
        else:
            status.level = DiagnosticStatus.OK
            status.message = "running"
        values = {
            "sim_time [s]": f"{rig.time:.3f}",
            "real_time_factor_achieved": f"{span / (wall - wall0):.3f}" if wall > wall0 else "nan",
            "touchscreen_rate [Hz]": f"{(self._touch_count - touch0) / span:.1f}" if span > 0 else "nan",
            "imu_rate [Hz]": f"{(self._imu_count - imu0) / span:.1f}" if span > 0 else "nan",
            "command_age [s]": f"{rig.command_age:.3f}",
            "commands_accepted": str(rig.commands_accepted),
            "commands_rejected_non_finite": str(rig.refusals.counts[NON_FINITE]),
            "commands_rejected_old": str(rig.refusals.counts[OLD]),
            "commands_rejected_future": str(rig.refusals.counts[FUTURE]),
            "ball_on_plate": str(rig.ball_on_plate).lower(),
            # Not runnable inside a sample's publish (a lock or sleep, not CPU load): 0 when DDS never stalls it.
            "publish_blocked_max [ms]": f"{self._publish_blocked.take_window() * 1e3:.3f}",
            "publish_blocked_max_since_start [ms]": f"{self._publish_blocked.longest_ever * 1e3:.3f}",
            "behind_real_time_dropped [s]": f"{self._slipped:.3f}",
        }
        if self.lockstep is not None:
            values["lockstep_stalls"] = str(self.lockstep.stalls)
            values["lockstep_references_late"] = str(self.lockstep.references_late)
            values["lockstep_first_answers_lost"] = str(self.lockstep.first_answers_lost)
        status.values = [KeyValue(key=k, value=v) for k, v in values.items()]
        plant = DiagnosticStatus(name=f"{self.get_name()}: {PLANT_STATUS}", hardware_id="simulator",
                                 level=DiagnosticStatus.OK, message=self._plant_name, values=self._plant_values)
        self.diag_pub.publish(DiagnosticArray(header=Header(stamp=self._stamp(rig.time)), status=[status, plant]))
        self._diag_window = (rig.time, wall, self._touch_count, self._imu_count)

    # Inputs ----------------------------------------------------------------------------

    def _on_command(self, msg) -> None:
        if self.lockstep is not None:
            self._on_lockstep_command(msg)
            return
        if self.config.real_time_factor > 0 and self._paused_since is None:
            self._advance(self._wall_target(), integrate=True)  # the old command acted until now
        self._take_command(msg)

    def _take_command(self, msg) -> None:
        refusal = self.rig.receive(msg.valve_x, msg.valve_y, msg.sequence, to_ns(msg.header.stamp), self._now_ns())
        if refusal is not None:
            self.get_logger().warning(f"refused: {refusal.reason}; treated as missing", throttle_duration_sec=1.0)

    def _now_ns(self) -> int:
        """Now on the clock the stamps use: simulated time with /clock, else this node's (wall) clock."""
        return to_ns(self._stamp(self.rig.time)) if self.clock_pub else self.get_clock().now().nanoseconds

    def _on_lockstep_command(self, msg) -> None:
        """Acts from the boundary the simulator waits at; the answer to it goes on."""
        self._take_command(msg)
        if self.lockstep.answer(_seconds(msg.header.stamp)) and self._paused_since is None:
            self._lockstep_go()

    def _on_reference(self, msg) -> None:
        if self.lockstep.reference_seen(_seconds(msg.header.stamp)) and self._paused_since is None:
            self._lockstep_go()

    def _on_push(self, request, response):
        return _answer(response, self.rig.push(request.dx, request.dy, request.dvx, request.dvy), "pushed")

    def _on_place_ball(self, request, response):
        return _answer(response, self.rig.place_ball(request.x, request.y, request.vx, request.vy), "placed")

    def _on_reset(self, request, response):
        return _answer(response, self.rig.reset(), "reset")

    def _on_config(self, config: SimulatorConfig) -> None:
        if config.paused != self.config.paused:
            self._set_paused(config.paused)
        self.config = config
        self.rig.config = config


def _seconds(stamp: Time) -> float:
    return stamp.sec + stamp.nanosec * 1e-9


def _answer(response, error: str | None, done: str):
    response.success = error is None
    response.message = done if error is None else error
    return response


def main(args=None) -> None:
    # As fast as possible: one sample instant, then commands and services, in turn.
    run("simulator", SimulatorNode, args, step=lambda node: node.step if node.runs_flat_out else None)


if __name__ == "__main__":
    main()
