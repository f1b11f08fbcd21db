"""The simulator node as a real process (started like ``ros2 run pamplate_sim simulator``)."""

import math
import os
import time
from pathlib import Path

import numpy as np
import pamplate_topics as topics
import pytest
import rclpy
from joins import gap_intervals
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from rclpy.qos import QoSProfile
from ros_processes import isolated_env, next_domain, start, stop, wait_for

from pamplate_msgs.msg import ValveCommand

#: Samples a probe that judges every sample holds per topic: minutes of them.
SAMPLES_HELD = 10_000


class Probe:
    """An rclpy node on the simulator's domain that records everything it publishes."""

    def __init__(self, domain: int, depth: int | None = None):
        """``depth``: of every subscription's history instead of its topic's (a probe the load
        keeps off the CPUs then takes the samples late, not never: with the sensor QoS's
        depth 5 it lost 3 of 4 samples at load 14, the SCHED_FIFO simulator none)."""
        self.domain = domain
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain)
        self.node = rclpy.create_node("simulator_test_probe", context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.received = {name: [] for name in ("touch", "imu", "state", "diag", "clock")}
        for key, topic in (
            ("touch", topics.TOUCHSCREEN),
            ("imu", topics.IMU),
            ("state", topics.STATE_TRUE),
            ("diag", topics.DIAGNOSTICS),
            ("clock", topics.CLOCK),
        ):
            qos = topic.qos if depth is None else QoSProfile(
                depth=depth, reliability=topic.qos.reliability, durability=topic.qos.durability)
            self.node.create_subscription(
                topic.type, topic.name, lambda msg, key=key: self.received[key].append((time.monotonic(), msg)), qos
            )
        self.command_pub = self.node.create_publisher(
            topics.VALVE_COMMAND.type, topics.VALVE_COMMAND.name, topics.VALVE_COMMAND.qos
        )
        self.clients = {
            name: self.node.create_client(kind, name)
            for name, kind in (topics.SIM_PUSH, topics.SIM_PLACE_BALL, topics.SIM_RESET)
        }

    def spin(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.005)

    def spin_for_stamps(self, seconds: float, *keys: str, timeout: float = 60.0) -> None:
        """Spin until the messages of every one of ``keys`` received span ``seconds`` of
        stamps: at load the probe takes them later than they were sent."""

        def spanned(key: str) -> bool:
            got = self.received[key]
            return len(got) > 1 and stamp(got[-1][1].header.stamp) - stamp(got[0][1].header.stamp) >= seconds

        assert wait_for(lambda: all(map(spanned, keys)), timeout, spin=self.spin), f"not {seconds} s of {keys}"

    def call(self, name: str, **fields):
        client = self.clients[name]
        assert client.wait_for_service(timeout_sec=20), f"{name} not offered"
        request = client.srv_type.Request(**fields)
        future = client.call_async(request)
        end = time.monotonic() + 10
        while not future.done() and time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.01)
        assert future.done(), f"{name} did not answer"
        return future.result()

    def command(self, valve_x: float, valve_y: float, seconds: float, rate: float = 200.0) -> None:
        end = time.monotonic() + seconds
        sequence = 0
        while time.monotonic() < end:
            msg = ValveCommand(valve_x=valve_x, valve_y=valve_y, sequence=sequence)
            msg.header.stamp = self.node.get_clock().now().to_msg()
            self.command_pub.publish(msg)
            sequence += 1
            self.spin(1.0 / rate)

    def latest(self, key: str):
        return self.received[key][-1][1]

    def clear(self) -> None:
        for values in self.received.values():
            values.clear()

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)


def stamp(t) -> float:
    return t.sec + t.nanosec * 1e-9


def assert_on_clock(stamps, period: float) -> None:
    """Stamps are on a ``period`` grid (a dropped best-effort message skips a multiple)."""
    steps = np.diff(stamps) / period
    assert np.min(steps) == pytest.approx(1.0, abs=1e-3)
    np.testing.assert_allclose(steps, np.round(steps), atol=1e-3)


def missing_samples(stamps, period: float, other, other_period: float) -> int:
    """Samples missing from ``stamps`` (on a ``period`` grid) in gaps that the other
    sensor's stamps do not share: real time slips by whole periods of both sensor clocks
    at once (the simulator fell behind), a dropped sample is missing from one."""
    steps = np.round(np.diff(stamps) / period).astype(int)
    other_gaps = gap_intervals(np.asarray(other), 1.5 * other_period)
    return sum(
        int(steps[i]) - 1
        for i in np.nonzero(steps > 1)[0]
        if not any(a < stamps[i + 1] and b > stamps[i] for a, b in other_gaps)
    )


def start_simulator(tmp_path, *parameters: str, name: str = "simulator"):
    domain = next_domain()
    args = ["--ros-args", *[item for p in parameters for item in ("-p", p)]] if parameters else []
    log = tmp_path / f"{name}.log"
    return domain, start("pamplate_sim", "simulator", *args, env=isolated_env(domain), log=log), log


@pytest.fixture(scope="module")
def sim(tmp_path_factory):
    domain, process, log = start_simulator(tmp_path_factory.mktemp("sim"), "seed:=3")
    probe = Probe(domain)
    try:
        up = wait_for(lambda: len(probe.received["touch"]) > 10, timeout=30, spin=probe.spin)
        assert up, f"no touchscreen messages:\n{log.read_text()}"
        yield probe, process, log
    finally:
        probe.close()
        code = stop(process)
        assert code == 0, f"exit code {code} on SIGINT:\n{log.read_text()}"


def test_publishes_the_drivers_topics_at_the_configured_rates(sim):
    sim_probe, process, log = sim
    probe = Probe(sim_probe.domain, depth=SAMPLES_HELD)
    try:
        probe.spin_for_stamps(2.0, "touch", "imu", "state")
        assert wait_for(lambda: probe.received["diag"], 30, spin=probe.spin)
    finally:
        probe.close()
    touches = [m for _, m in probe.received["touch"]]
    imus = [m for _, m in probe.received["imu"]]
    states = [m for _, m in probe.received["state"]]
    # The rates are in the stamps (the sensor clocks: 200 Hz, Y 1 ms after X) and in the
    # simulator's own diagnostics; every sample of the stamps' span arrived but those a
    # slip of real time skipped.
    imu_stamps, touch_stamps = [stamp(m.header.stamp) for m in imus], [stamp(m.x_stamp) for m in touches]
    assert_on_clock(imu_stamps, 5e-3)
    assert_on_clock(touch_stamps, 5e-3)
    missing = (missing_samples(touch_stamps, 5e-3, imu_stamps, 5e-3),
               missing_samples(imu_stamps, 5e-3, touch_stamps, 5e-3))
    assert missing == (0, 0), f"{missing} of {len(touches)}, {len(imus)}"
    assert all(stamp(m.y_stamp) - stamp(m.x_stamp) == pytest.approx(1e-3, abs=2e-6) for m in touches)
    assert 0 < time.time() - stamp(touches[-1].header.stamp) < 60  # wall-clock stamps (taken late at load)
    touch = touches[-1]
    assert touch.touching and abs(touch.x) < 2e-3 and abs(touch.y) < 2e-3 and touch.header.frame_id == "plate"
    imu = imus[-1]
    assert imu.header.frame_id == "imu" and imu.orientation_covariance[0] == -1.0
    assert imu.linear_acceleration.z == pytest.approx(9.81, abs=0.2)
    assert states[-1].x == 0.0 and states[-1].theta_x == 0.0  # equilibrium: nothing moves
    status = probe.latest("diag").status[0]
    values = {kv.key: kv.value for kv in status.values}
    assert float(values["touchscreen_rate [Hz]"]) == pytest.approx(200.0, abs=1.0)
    assert float(values["imu_rate [Hz]"]) == pytest.approx(200.0, abs=1.0)
    assert float(values["real_time_factor_achieved"]) == pytest.approx(1.0, abs=0.15)


def test_valve_command_tilts_the_plate_then_stale_command_goes_neutral(sim):
    probe, _, _ = sim
    assert probe.call("sim/reset").success
    probe.clear()
    probe.command(5.02, 5.0, seconds=0.15)  # small: the open-loop plate is unstable

    def tilting():
        return any(m.dp_x > 500.0 and m.theta_x_dot > 0.1 and m.dp_y == 0.0 for _, m in probe.received["state"])

    assert wait_for(tilting, 3.0, spin=probe.spin), "no tilt towards +theta_x"
    # REP-103: angular_velocity.y = -theta_x_dot (beyond the -0.0017 rad/s bias and noise).
    assert wait_for(lambda: any(m.angular_velocity.y < -0.1 for _, m in probe.received["imu"]), 3.0,
                    spin=probe.spin)
    probe.spin(0.8)  # command_timeout, then the lag decays towards neutral's dp = 0
    # dp_x rises while a command is held and falls once it ran out; from its last rise on
    # (in simulated time, whatever the load did to the command stream) it decays.
    states = [m for _, m in probe.received["state"]]
    rising = [b for a, b in zip(states, states[1:], strict=False) if b.dp_x > a.dp_x]
    last_rise = rising[-1]
    later = [m for m in states if stamp(m.header.stamp) > stamp(last_rise.header.stamp) + 5 * 0.05]
    assert later, "no state 5 tau_v after the command ran out"
    assert all(abs(m.dp_x) < 0.01 * last_rise.dp_x for m in later)  # exp(-5) = 0.7 %
    assert probe.call("sim/reset").success


def test_push_place_and_reset(sim):
    probe, _, _ = sim
    assert probe.call("sim/reset").success
    answer = probe.call("sim/push", dvx=0.1, dvy=0.0, dx=0.0, dy=0.0)
    assert answer.success, answer.message
    probe.clear()
    probe.spin(0.1)
    assert probe.latest("state").x_dot == pytest.approx(0.1, abs=0.01)
    refused = probe.call("sim/push", dx=1.0, dy=0.0, dvx=0.0, dvy=0.0)
    assert not refused.success and "off the plate" in refused.message
    assert probe.call("sim/place_ball", x=0.05, y=-0.03, vx=0.0, vy=0.0).success
    probe.clear()
    probe.spin(0.05)
    touch = probe.latest("touch")
    assert touch.x == pytest.approx(0.05, abs=1e-3) and touch.y == pytest.approx(-0.03, abs=1e-3)
    assert probe.call("sim/reset").success
    probe.clear()
    probe.spin(0.05)
    assert probe.latest("state").x == 0.0


def test_ball_off_the_plate_is_no_touch_and_an_error(sim):
    probe, _, _ = sim
    assert probe.call("sim/place_ball", x=0.17, y=0.0, vx=0.5, vy=0.0).success
    probe.clear()
    assert wait_for(lambda: probe.received["touch"] and not probe.latest("touch").touching, 2.0, spin=probe.spin)
    assert math.isnan(probe.latest("touch").x) and probe.latest("touch").pressure_raw == 0
    assert wait_for(lambda: probe.received["diag"] and probe.latest("diag").status[0].level == b"\x02", 3.0,
                    spin=probe.spin)
    assert "left the plate" in probe.latest("diag").status[0].message
    assert probe.call("sim/reset").success
    probe.clear()
    assert wait_for(lambda: probe.received["touch"] and probe.latest("touch").touching, 2.0, spin=probe.spin)


def test_non_finite_command_is_ignored_with_a_warning(sim):
    probe, _, log = sim
    assert probe.call("sim/reset").success
    probe.clear()

    def rejected() -> int:  # NaN commands go on until ten refusals are counted: how many
        probe.command(float("nan"), 5.0, seconds=0.05)  # fit in a wall-clock window is load
        diags = probe.received["diag"]
        values = {kv.key: kv.value for kv in diags[-1][1].status[0].values} if diags else {}
        return int(values.get("commands_rejected_non_finite", 0))

    assert wait_for(lambda: rejected() >= 10, 60.0)
    assert probe.latest("state").dp_x == 0.0
    assert "is not finite" in log.read_text()  # the refusal reason of pamplate_runtime.stamps.check_command


def first_in_line(pid: int) -> None:
    """Nice -20 for the process group of ``pid`` and for its session's autogroup. With autogroups
    (Linux's default for desktops and this machine's), a thread's nice ranks it only within its
    session, and each session's group gets an equal share of the CPUs: beside two CPU-bound
    processes of two other sessions, the simulator under a nice of -20 alone made 0.6-1.4
    simulated s per wall s, with its group's nice too 2.8-3.0 (measured)."""
    os.setpriority(os.PRIO_PGRP, pid, -20)
    autogroup = Path(f"/proc/{pid}/autogroup")
    if autogroup.exists():
        autogroup.write_text("-20")


def test_fast_mode_publishes_clock_and_is_not_wall_locked(tmp_path):
    domain, process, log = start_simulator(tmp_path, "real_time_factor:=0.0")
    # First in line for a CPU, whatever else the machine runs: then a simulator that is not
    # locked to the wall clock runs ahead of it, one that is cannot. Its own diagnostics
    # say how fast, per simulated second (a probe starved by the load would lag behind).
    # Simulated time per CPU second does not tell the two apart: a real-time simulator
    # using 56 % of a core makes 1.8 simulated s per CPU s on a 2.4 GHz EPYC VM.
    first_in_line(process.pid)
    probe = Probe(domain)
    try:
        assert wait_for(lambda: len(probe.received["diag"]) >= 4, 60, spin=probe.spin), log.read_text()
        factors = [float(next(kv.value for kv in m.status[0].values if kv.key == "real_time_factor_achieved"))
                   for _, m in probe.received["diag"][1:4]]  # the first window holds the start-up
        assert max(factors) > 1.1, f"simulated s per wall s: {factors}"
        touch = probe.latest("touch")
        assert stamp(touch.header.stamp) < 1e6  # simulated time, not wall time
        assert round(touch.y_stamp.nanosec % 5_000_000) == 1_000_000  # Y at k * 5 ms + 1 ms
    finally:
        probe.close()
        assert stop(process) == 0, log.read_text()


def test_configured_rates_are_the_published_rates(tmp_path):
    domain, process, log = start_simulator(
        tmp_path, "touchscreen.rate:=100.0", "touchscreen.x_to_y_delay:=0.002", "imu.rate:=250.0"
    )
    probe = Probe(domain, depth=SAMPLES_HELD)
    try:
        assert wait_for(lambda: len(probe.received["imu"]) > 10, 30, spin=probe.spin), log.read_text()
        probe.clear()
        probe.spin_for_stamps(1.5, "touch", "imu")
        touch_stamps = [stamp(m.x_stamp) for _, m in probe.received["touch"]]
        imu_stamps = [stamp(m.header.stamp) for _, m in probe.received["imu"]]
        assert_on_clock(touch_stamps, 0.010)
        assert_on_clock(imu_stamps, 0.004)
        assert all(stamp(m.y_stamp) - stamp(m.x_stamp) == pytest.approx(2e-3, abs=2e-6)
                   for _, m in probe.received["touch"])
        # Every sample of the stamps' span arrived but those a slip of real time skipped.
        missing = (missing_samples(touch_stamps, 0.010, imu_stamps, 0.004),
                   missing_samples(imu_stamps, 0.004, touch_stamps, 0.010))
        assert missing == (0, 0), f"{missing} of {len(touch_stamps)}, {len(imu_stamps)}"
    finally:
        probe.close()
        assert stop(process) == 0, log.read_text()


@pytest.mark.parametrize(
    "parameter, words",
    [
        ("plant.ball_mass:=-0.067", "plant.ball_mass must be within 0.001 to 2 kg"),
        ("plant.valve_time_constant:=0.0", "plant.valve_time_constant must be within"),
        ("imu.lowpass_cutoff:=.nan", "imu.lowpass_cutoff must be within"),
        ("plant.plate_mass:=3", "plant.plate_mass must be a real number"),
        ("real_time_factor:=-2.0", "real_time_factor must be within 0 to 100"),
    ],
)
def test_bad_parameter_stops_the_node_naming_it(tmp_path, parameter, words):
    _, process, log = start_simulator(tmp_path, parameter)
    try:
        code = process.wait(timeout=30)
    finally:
        stop(process)
    assert code != 0
    assert words in log.read_text(), log.read_text()


def test_paused_time_stands_still_until_resumed(tmp_path):
    """``paused`` (how the launcher starts it): no message and no simulated time pass;
    resumed, simulated time goes on from 0 and real-time stamps are wall time again."""
    domain, process, log = start_simulator(tmp_path, "paused:=true")
    probe = Probe(domain)
    try:
        client = AsyncParameterClient(probe.node, "simulator")
        assert client.wait_for_services(20), log.read_text()
        probe.spin(1.5)
        assert not probe.received["imu"] and not probe.received["touch"]
        future = client.set_parameters([Parameter("paused", value=False)])
        assert wait_for(future.done, 10, spin=probe.spin) and future.result().results[0].successful
        resumed = probe.node.get_clock().now().nanoseconds * 1e-9
        assert wait_for(lambda: len(probe.received["imu"]) > 20, 10, spin=probe.spin), log.read_text()
        first = stamp(probe.received["imu"][0][1].header.stamp)
        assert resumed - 0.1 < first < resumed + 0.1  # not 1.5 s in the past
        states = [m for _, m in probe.received["state"]]
        assert all(abs(m.x) < 1e-3 and abs(m.theta_x) < 1e-3 for m in states[:5])  # as it was at t = 0
        assert "running from t = 0.000 s" in log.read_text()
    finally:
        probe.close()
        assert stop(process) == 0, log.read_text()


def test_randomize_seed_runs_the_drawn_plant_names_it_and_flags_the_end_stops(tmp_path):
    from pamplate_sim.plant import load_plant_params
    from pamplate_sim.randomize import simulator_plant
    from ros_processes import CONFIG

    expected = simulator_plant(load_plant_params(CONFIG / "plant.yaml"), 7)
    domain, process, log = start_simulator(tmp_path, "randomize_seed:=7")
    probe = Probe(domain)
    try:
        def named():
            return [s for _, m in probe.received["diag"] for s in m.status if s.name == "simulator: simulated plant"]

        assert wait_for(named, 30, spin=probe.spin), log.read_text()
        assert named()[-1].message == "randomised plant of seed 7"
        assert {kv.key: kv.value for kv in named()[-1].values} == expected.values
        assert f"simulating {expected.summary}" in log.read_text()
        probe.clear()

        def at_stop():
            return [m for _, m in probe.received["state"] if m.at_end_stop_x]

        def pressing(seconds):
            """Full opening on x, held (however slowly a busy machine delivers it): the plate swings into
            its end stop. A ball that rolled off first (the drawn level offset) freezes the plant: put back."""
            if probe.received["touch"] and not probe.latest("touch").touching:
                assert probe.call("sim/reset").success
            probe.command(10.0, 5.0, seconds=seconds)

        assert probe.call("sim/reset").success
        assert wait_for(lambda: len(at_stop()) >= 3, 60, interval=0.2, spin=pressing), \
            f"no end stop flagged in {len(probe.received['state'])} states"
        states = [m for _, m in probe.received["state"]]
        limit = float(expected.effects.end_stop[0, 0])
        assert max(abs(m.theta_x) for m in states) <= limit
        assert all(m.theta_x > 0.8 * limit for m in at_stop())
        assert not any(m.at_end_stop_y for m in states)
    finally:
        probe.close()
        assert stop(process) == 0, log.read_text()
