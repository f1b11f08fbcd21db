"""Lock-step: the simulator advances one control period at a time, each once it is answered.

The rule itself (pamplate_sim.lockstep, no ROS), then the simulator process with the
test as its controller: simulated time stands still while the answer is missing, goes
on with it, and a controller that stops answering is logged as a stall after
``lockstep_timeout`` instead of being waited for forever or silently skipped; and the
whole loop, run twice with the same seed, once beside two CPU-bound processes, gives the
same true states.
"""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pamplate_topics as topics
import pytest
from builtin_interfaces.msg import Time
from pamplate_sim.lockstep import (
    FIRST_ANSWER_LOST,
    NO_CONTROLLER,
    REFERENCE_LATE,
    STALL,
    LockStep,
    PeriodicStream,
    unheard,
)
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from rclpy.qos import QoSProfile
from ros_processes import STARTUP, isolated_env, lockstep_timeout, start, stop, wait_for

from pamplate_msgs.msg import ValveCommand

PERIOD = 0.005  # [s]


def test_the_answer_is_a_command_stamped_at_or_after_the_boundary():
    lock = LockStep(PERIOD, timeout=1.0)
    assert lock.next_boundary(wall=10.0) == pytest.approx(PERIOD) and lock.waiting
    with pytest.raises(RuntimeError, match="not answered"):
        lock.next_boundary(wall=10.0)
    assert not lock.answer(0.0)  # the previous period's command
    assert lock.waiting
    assert lock.answer(PERIOD - 1e-9)  # the same instant, rounded to whole ns
    assert not lock.waiting and lock.answers == 1
    assert not lock.answer(PERIOD)  # nothing asked
    assert lock.next_boundary(wall=10.1) == pytest.approx(2 * PERIOD)


def test_before_the_first_answer_time_does_not_start_then_a_missing_one_is_a_stall():
    lock = LockStep(PERIOD, timeout=1.0)
    lock.next_boundary(wall=0.0)
    assert lock.check(0.99, controller_on_graph=False) is None
    assert lock.check(1.0, controller_on_graph=False) == NO_CONTROLLER and lock.waiting and lock.stalls == 0
    assert lock.check(1.5, controller_on_graph=False) is None  # a fresh timeout
    assert lock.answer(PERIOD)
    lock.next_boundary(wall=3.0)
    assert lock.check(3.5, controller_on_graph=True) is None
    lock.restart_wait(3.5)  # resumed after a pause
    assert lock.check(4.2, controller_on_graph=True) is None
    assert lock.check(4.5, controller_on_graph=True) == STALL and not lock.waiting and lock.stalls == 1
    assert lock.check(10.0, controller_on_graph=True) is None  # nothing to wait for
    with pytest.raises(ValueError):
        LockStep(0.0, 1.0)


def test_a_controller_on_the_graph_whose_first_answer_is_lost_gets_the_next_period():
    """Its timer, on /clock, fires once per instant: a lost answer is never sent again."""
    lock = LockStep(PERIOD, timeout=1.0)
    lock.next_boundary(wall=0.0)
    assert lock.check(0.99, controller_on_graph=True) is None
    assert lock.check(1.0, controller_on_graph=True) == FIRST_ANSWER_LOST and not lock.waiting
    assert lock.first_answers_lost == 1 and lock.stalls == 0
    assert lock.next_boundary(wall=1.0) == pytest.approx(2 * PERIOD)
    assert lock.answer(2 * PERIOD) and lock.answers == 1


def test_a_boundary_at_which_a_reference_is_due_waits_for_it_too():
    lock = LockStep(PERIOD, timeout=1.0)
    lock.next_boundary(0.0)
    assert not lock.reference_seen(0.0)  # the controller has not answered
    assert lock.answer(PERIOD)
    lock.next_boundary(0.0)
    assert lock.answer(2 * PERIOD)  # the reference's period is not known yet: not waited for
    assert not lock.reference_seen(2 * PERIOD)  # now it is: 10 ms
    lock.next_boundary(0.0)
    assert lock.answer(3 * PERIOD)  # none due at 15 ms
    lock.next_boundary(0.0)
    assert not lock.answer(4 * PERIOD) and lock.waiting  # one due at 20 ms
    assert lock.reference_due_at == pytest.approx(4 * PERIOD)
    assert lock.reference_seen(4 * PERIOD) and not lock.waiting
    for k in (5, 6):
        lock.next_boundary(10.0)
        lock.answer(k * PERIOD)
    assert lock.waiting and lock.check(10.09, controller_on_graph=True) is None
    assert lock.check(10.2, controller_on_graph=True) == REFERENCE_LATE  # a skipped set-point is not waited for
    assert not lock.waiting
    assert lock.references_late == 1 and lock.stalls == 0


def test_the_reference_period_is_the_longer_of_its_last_two_intervals():
    stream = PeriodicStream()
    assert not stream.due(100.0)
    for stamp in (0.0, 0.010, 0.020):
        stream.seen(stamp)
    assert stream.period == pytest.approx(0.010)
    assert not stream.due(0.025) and stream.due(0.030)
    stream.seen(0.015)  # late, out of order: nothing learnt
    assert stream.last == pytest.approx(0.020) and stream.period == pytest.approx(0.010)
    for stamp in (0.055, 0.085):  # 30 Hz on a 5 ms lock-step: 35 ms, then 30 ms
        stream.seen(stamp)
    assert stream.period == pytest.approx(0.035)
    assert not stream.due(0.115) and stream.due(0.120)


def test_with_a_publisher_on_the_graph_the_first_messages_are_waited_for_too():
    stream = PeriodicStream(expected=True)
    assert stream.due(0.005)  # none yet: due at every boundary until the period is learnt
    stream.give_up(0.005)
    assert not stream.due(0.005) and stream.due(0.010)
    stream.seen(0.010)
    assert not stream.due(0.010) and stream.due(0.015)  # one interval is not a period yet
    stream.seen(0.020)
    assert not stream.due(0.025) and stream.due(0.030)  # learnt: one period after the last
    assert not PeriodicStream().due(0.005)  # no publisher: nothing due before the period is known


def test_time_starts_once_every_valve_command_publisher_listens_to_what_the_simulator_publishes():
    topics_ = {"/touchscreen": [], "/clock": ["/controller", "/recorder"], "/imu": ["/controller"]}
    assert unheard([], topics_) == ["no valve command publisher"]
    assert unheard(["/controller"], topics_) == ["/controller on /touchscreen"]
    assert unheard(["/controller", "/rig2/controller"], {**topics_, "/touchscreen": ["/controller"]}) == [
        "/rig2/controller on /clock", "/rig2/controller on /imu", "/rig2/controller on /touchscreen"]
    assert unheard(["/controller"], {**topics_, "/touchscreen": ["/controller"]}) == []


def _stamp(seconds: float) -> Time:
    ns = round(seconds * 1e9)
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


class Controller:
    """The test as the controller: it sees /clock (and listens to the sensors, as the simulator
    waits for) and answers the periods it is told to."""

    def __init__(self, node, sensors: bool = True):
        self.node = node
        self.clock: list[float] = []
        node.create_subscription(topics.CLOCK.type, topics.CLOCK.name,
                                 lambda m: self.clock.append(m.clock.sec + m.clock.nanosec * 1e-9), topics.CLOCK.qos)
        self.samples: dict[str, list[float]] = {topics.TOUCHSCREEN.name: [], topics.IMU.name: []}  # stamps [s]
        for topic in (topics.TOUCHSCREEN, topics.IMU) if sensors else ():
            node.create_subscription(topic.type, topic.name, lambda m, seen=self.samples[topic.name]: seen.append(
                m.header.stamp.sec + m.header.stamp.nanosec * 1e-9), topic.qos)
        self.valves = node.create_publisher(topics.VALVE_COMMAND.type, topics.VALVE_COMMAND.name,
                                            topics.VALVE_COMMAND.qos)

    @property
    def now(self) -> float:
        return self.clock[-1] if self.clock else 0.0

    def answer(self) -> None:
        msg = ValveCommand(valve_x=5.0, valve_y=5.0)
        msg.header.stamp = _stamp(self.now)
        self.valves.publish(msg)

    def answer_until(self, t: float, timeout: float = 60.0) -> None:
        """Answer every period until simulated time reaches ``t``."""
        def answered() -> bool:
            if self.now < t - 1e-9:
                self.answer()
            return self.now >= t - 1e-9

        assert wait_for(answered, timeout, interval=0.002, spin=self.node.spin_for), f"stuck at {self.now}"


def _simulator(ros_node, tmp_path, timeout: float):
    log = tmp_path / "simulator.log"
    process = start("pamplate_sim", "simulator", "--ros-args", "-p", "lockstep:=true", "-p", "seed:=1",
                    "-p", f"lockstep_period:={PERIOD}", "-p", f"lockstep_timeout:={timeout}",
                    env=isolated_env(ros_node.domain_id), log=log)
    return process, log


def test_simulated_time_waits_for_the_answer_and_goes_on_with_it(ros_node, tmp_path):
    controller = Controller(ros_node)
    process, log = _simulator(ros_node, tmp_path, timeout=30.0)
    try:
        assert wait_for(lambda: controller.clock, 60, spin=ros_node.spin_for), log.read_text()
        assert controller.now == pytest.approx(PERIOD)
        controller.answer_until(0.1)
        ros_node.spin_for(1.0)  # unanswered: time stands still (the timeout is far off)
        assert max(controller.clock) == pytest.approx(0.1)
        controller.answer()
        assert wait_for(lambda: controller.now > 0.1, 30, spin=ros_node.spin_for)
        assert controller.now == pytest.approx(0.1 + PERIOD)
        steps = sorted(set(controller.clock))
        assert steps == pytest.approx([PERIOD * k for k in range(1, len(steps) + 1)])  # one period at a time
    finally:
        assert stop(process) == 0, log.read_text()
    assert "stall" not in log.read_text()


def test_simulated_time_does_not_start_before_the_controller_listens_to_the_sensors(ros_node, tmp_path):
    controller = Controller(ros_node, sensors=False)
    process, log = _simulator(ros_node, tmp_path, timeout=30.0)
    try:
        waiting = "waiting for /pamplate_test_probe on /imu, /pamplate_test_probe on /touchscreen"
        assert wait_for(lambda: controller.clock or waiting in log.read_text(), STARTUP, spin=ros_node.spin_for)
        ros_node.spin_for(1.0)
        assert not controller.clock, log.read_text()  # its samples would be lost on it: no /clock either
        assert waiting in log.read_text()
        Controller(ros_node)  # now it listens
        assert wait_for(lambda: controller.clock, 60, spin=ros_node.spin_for), log.read_text()
        assert controller.now == pytest.approx(PERIOD)
    finally:
        assert stop(process) == 0, log.read_text()


def test_until_the_first_answer_its_repeated_clock_comes_with_the_samples_again(ros_node, tmp_path):
    controller = Controller(ros_node)
    process, log = _simulator(ros_node, tmp_path, timeout=30.0)
    try:
        repeated = lambda: controller.clock.count(controller.now) >= 3  # noqa: E731
        assert wait_for(repeated, 60, spin=ros_node.spin_for), log.read_text()
        assert controller.now == pytest.approx(PERIOD)
        for stamps in controller.samples.values():  # a late joiner's readers may have missed them
            assert stamps and all(stamps.count(t) >= 2 for t in stamps), stamps
        controller.answer_until(2 * PERIOD)
        assert wait_for(repeated, 60, spin=ros_node.spin_for)
        for stamps in controller.samples.values():  # answered once: only /clock again
            later = [t for t in stamps if t > PERIOD + 1e-9]
            assert later and len(set(later)) == len(later), later
    finally:
        assert stop(process) == 0, log.read_text()


def test_a_controller_that_stops_answering_is_a_logged_stall(ros_node, tmp_path):
    controller = Controller(ros_node)
    process, log = _simulator(ros_node, tmp_path, timeout=0.5)
    try:
        assert wait_for(lambda: controller.clock, 60, spin=ros_node.spin_for), log.read_text()
        controller.answer_until(0.05)
        assert wait_for(lambda: controller.now >= 0.05 + 2 * PERIOD, 30, spin=ros_node.spin_for)
    finally:
        assert stop(process) == 0, log.read_text()
    text = log.read_text()
    assert "lock-step stall 1 at t = 0.050 s: no valve command stamped t = 0.050 s within 0.5 s (wall)" in text
    assert "use_sim_time" in text


def test_a_first_answer_lost_on_the_way_does_not_hold_the_start_forever(ros_node, tmp_path):
    """The controller is on the graph and saw t = 5 ms, but its answer never arrived (as when
    it was sent before the simulator had discovered the controller's publisher)."""
    controller = Controller(ros_node)
    process, log = _simulator(ros_node, tmp_path, timeout=0.5)
    try:
        assert wait_for(lambda: controller.clock, 60, spin=ros_node.spin_for), log.read_text()
        assert controller.now == pytest.approx(PERIOD)  # not answered: the answer was lost
        assert wait_for(lambda: controller.now > PERIOD, 30, spin=ros_node.spin_for), log.read_text()
        assert controller.now == pytest.approx(2 * PERIOD)
        controller.answer_until(0.05)
    finally:
        assert stop(process) == 0, log.read_text()
    text = log.read_text()
    assert "no command stamped t = 0.005 s came within 0.5 s (wall)" in text
    assert "Going on one period (1 so far)" in text and "stall" not in text


class TrueState:
    """The simulator's true state by stamp, as the test receives it."""

    def __init__(self, node):
        self.by_stamp: dict[int, tuple[float, ...]] = {}
        qos = topics.STATE_TRUE.qos
        self.subscription = node.create_subscription(
            topics.STATE_TRUE.type, topics.STATE_TRUE.name, self._on_state,
            QoSProfile(depth=1000, reliability=qos.reliability, durability=qos.durability))

    def _on_state(self, msg) -> None:
        stamp = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
        self.by_stamp[stamp] = (msg.x, msg.y, msg.theta_x, msg.theta_y, msg.dp_x, msg.dp_y)

    @property
    def latest(self) -> float:
        return max(self.by_stamp, default=0) * 1e-9


def _closed_loop(ros_node, tmp_path, name: str, simulated: float) -> dict[int, tuple[float, ...]]:
    """The true states of a lock-step run (ball 50 mm off centre, seeded noise) of ``simulated`` s."""
    env = isolated_env(ros_node.domain_id)
    state = TrueState(ros_node)
    logs = {node: tmp_path / f"{name}-{node}.log" for node in ("controller", "reference", "simulator")}
    normal = ("-p", "realtime_priority:=0")  # as launch --lockstep: SCHED_FIFO let the pair outrun the test
    processes = [start("pamplate_control", "controller", "--ros-args", "-p", "use_sim_time:=true", *normal, env=env,
                       log=logs["controller"]),
                 start("pamplate_control", "reference", "--ros-args", "-p", "use_sim_time:=true", env=env,
                       log=logs["reference"])]
    processes.append(start("pamplate_sim", "simulator", "--ros-args", "-p", "lockstep:=true", "-p", "seed:=7", *normal,
                           "-p", "initial_x:=0.05", "-p", "paused:=true", env=env, log=logs["simulator"]))
    try:
        # Resumed once the test sees every publisher (discovery took 10 s and more at load 20).
        seen = lambda: all(ros_node.count_publishers(t) for t in ("/state/true", "/valve_command", "/reference"))  # noqa: E731
        assert wait_for(seen, STARTUP, spin=ros_node.spin_for)
        ros_node.spin_for(1.0)  # the endpoints match
        client = AsyncParameterClient(ros_node, "simulator")
        assert client.wait_for_services(STARTUP)
        resumed = client.set_parameters([Parameter("paused", value=False)])
        assert wait_for(resumed.done, 60, spin=ros_node.spin_for) and resumed.result().results[0].successful
        assert wait_for(lambda: state.latest >= simulated, lockstep_timeout(simulated), spin=ros_node.spin_for), \
            logs["simulator"].read_text()
    finally:
        codes = [stop(p) for p in processes]
        ros_node.destroy_subscription(state.subscription)  # the next run's states are not this one's
    assert codes == [0, 0, 0]
    assert "stall" not in logs["simulator"].read_text()
    return state.by_stamp


def test_a_busy_machine_makes_the_run_slower_not_different(ros_node, tmp_path):
    """The same seeded run twice, once beside two CPU-bound processes: the same true states."""
    simulated = 3.0  # [s]
    quiet = _closed_loop(ros_node, tmp_path, "quiet", simulated)
    hogs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(2)]
    try:
        busy = _closed_loop(ros_node, tmp_path, "busy", simulated)
    finally:
        for hog in hogs:
            hog.kill()
            hog.wait()
    common = sorted(set(quiet) & set(busy))
    expected = simulated * 200.0  # state/true at the IMU rate
    assert len(common) > 0.8 * expected, (len(quiet), len(busy))
    differences = np.abs(np.array([quiet[t] for t in common]) - np.array([busy[t] for t in common]))
    assert differences.max() == 0.0, f"first at t = {common[int(np.argmax(differences.max(axis=1) > 0))] * 1e-9} s"
    moved = [abs(quiet[t][0] - 0.05) for t in common]
    assert max(moved) > 0.01  # the controller did bring the ball in: there was something to differ
