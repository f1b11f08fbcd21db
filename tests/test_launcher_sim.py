"""The launcher runs the whole simulated graph as ``ros2 run pamplate_bringup launch`` does.

A short version of the demo (ball placed off centre, stabilized, then the circle)
ends by ``--duration`` with exit code 0, a bag, a report and no process left; the
ball is stabilized; the bag holds every topic at its configured rate; the metrics
from the bag match those from the same run's messages received live by the test.
Killing one node makes the launcher stop the rest and exit non-zero naming it;
SIGINT mid-run stops everything in order and closes the bag.

Every run is ``--lockstep``: simulated time advances each control period once the
controller has answered it, so a busy machine makes a run slower, not different.
Durations and rates are in simulated seconds; wall-clock timeouts only catch a hang.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import time

import pamplate_topics
import pytest
import yaml
from pamplate_bringup.bag_reader import read_bag
from pamplate_bringup.experiment_data import ExperimentBuilder
from pamplate_runtime.params_files import node_key
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile
from ros_processes import (
    CONFIG,
    LOCKSTEP_LAUNCH,
    ROOT,
    alive,
    isolated_env,
    lockstep_timeout,
    run_launch,
    start,
    stop,
    wait_for,
)

from pamplate_bringup import analysis

PLACE = (0.08, -0.06)   # [m] 100 mm off centre
CIRCLE_AT = 7.0         # [s] simulated
DURATION = 16.0         # [s] simulated: 2 s into the circle, then most of a 10 s lap


def _scenario_file(tmp_path):
    path = tmp_path / "experiments.yaml"
    path.write_text(yaml.safe_dump({"scenarios": {"short_demo": {
        "duration": DURATION,
        "parameters": {"reference": {"trajectory": "center"}},
        "events": [{"at": 0.5, "place_ball": {"x": PLACE[0], "y": PLACE[1]}},
                   {"at": CIRCLE_AT, "set_parameters": {"node": "reference", "parameters": {"trajectory": "circle"}}}],
    }}}))
    return path


def _pids(log_text: str) -> dict[str, int]:
    return {name: int(pid) for name, pid in re.findall(r"\[launch\] started (\w+) \(pid (\d+)\)", log_text)}


def _rate(node_yaml: str, node: str, *keys: str) -> float:
    value = yaml.safe_load((CONFIG / node_yaml).read_text())[node_key(node)]["ros__parameters"]
    for key in keys:
        value = value[key]
    return float(value)


class LiveRecorder:
    """The test's own subscriptions to the topics the compared metrics use, as they happened.

    Only those: every extra Python subscriber costs CPU the real-time loop needs on a
    2-core machine.
    """

    TOPICS = (pamplate_topics.STATE_TRUE, pamplate_topics.REFERENCE, pamplate_topics.VALVE_COMMAND,
              pamplate_topics.EXPERIMENT_EVENT)

    def __init__(self, node):
        self.builder = ExperimentBuilder()
        node.set_parameters([Parameter("use_sim_time", value=True)])  # received at /clock, as the recorder
        self.clock = node.get_clock()
        for topic in self.TOPICS:  # a history for the whole run: a test process a busy machine delays loses none
            qos = QoSProfile(depth=10_000, reliability=topic.qos.reliability, durability=topic.qos.durability)
            node.create_subscription(topic.type, topic.name, self._callback(node.resolve_topic_name(topic.name)), qos)

    def _callback(self, name):
        return lambda msg: self.builder.add(name, msg, self.clock.now().nanoseconds)


def test_demo_run_stabilizes_records_and_reports(ros_node, tmp_path):
    live = LiveRecorder(ros_node)
    run = tmp_path / "run"
    log = tmp_path / "launch.log"
    code = run_launch(ros_node, log, DURATION, "--scenario", "short_demo", "--experiments",
                      str(_scenario_file(tmp_path)), "--record", str(run))
    text = log.read_text()
    assert code == 0, text[-5000:]
    pids = _pids(text)
    assert set(pids) == {"recorder", "simulator", "reference", "controller"}
    assert not [name for name, pid in pids.items() if alive(pid)], "processes left behind"
    assert "[launch] bag:" in text and "[launch] report:" in text

    metrics = yaml.safe_load((run / "report" / "metrics.json").read_text())
    settling = metrics["settling"]
    assert settling["cause"].startswith("place_ball")
    assert settling["initial_deviation_m"] == pytest.approx(0.1, abs=0.01)
    assert settling["settled"], settling
    assert settling["settling_time_s"] < 5.0      # the paper's rig: about 5 s
    assert settling["steady_state_error_m"] < 0.005
    assert metrics["tracking"]["rms_error_m"] < 0.02
    assert "ball_off_plate" not in metrics["faults"]["controller"]

    # Every topic at its configured rate, in simulated time (header stamps between the start
    # and stop events). In lock-step the simulator and the controller publish once per
    # simulated period, however busy the machine: 1 %. The reference node is waited for
    # at most 0.1 s of wall time per set-point, so a starved one may fall behind: 5 %.
    # (The recorder's receive times are its own /clock when each arrived: in bursts.)
    data, config = read_bag(run / "bag")
    assert yaml.safe_load(config)["nodes"]["simulator"]["params_files"]
    control_rate = _rate("controller.yaml", "controller", "rate")
    expected = {
        "touch": (_rate("simulator.yaml", "simulator", "touchscreen", "rate"), 0.99),
        "imu": (_rate("simulator.yaml", "simulator", "imu", "rate"), 0.99),
        "true": (_rate("simulator.yaml", "simulator", "imu", "rate"), 0.99),
        "reference": (_rate("reference.yaml", "reference", "rate"), 0.95),
        "valve": (control_rate, 0.99),
        "status": (control_rate, 0.99),
    }
    for kind, (rate, fraction) in expected.items():
        stamps = data.series[kind].t
        span = stamps[-1] - stamps[0]
        assert span > DURATION - 0.25, (kind, span)  # the window: the launcher's clock, a little behind
        assert fraction * rate * span <= len(stamps) <= 1.01 * rate * span + 1, (kind, len(stamps), span)
    assert "reference stale" not in " ".join(note.message for note in data.status_messages)
    assert metrics["faults"]["modes"]["failsafe"] == 0.0  # no sensor ever late, however busy the machine
    for topic in ("state/estimate", "/diagnostics"):
        assert len(data.receive_times[topic]) > 0, topic
    assert [e.name for e in data.events] == ["place_ball", "set_parameters"]

    # The same run's messages as the test received them give the same metrics.
    direct = analysis.metrics(live.builder.build())
    assert direct["settling"]["settling_time_s"] == pytest.approx(settling["settling_time_s"], abs=0.05)
    assert direct["settling"]["initial_deviation_m"] == pytest.approx(settling["initial_deviation_m"], rel=0.02)
    assert direct["tracking"]["rms_error_m"] == pytest.approx(metrics["tracking"]["rms_error_m"], rel=0.02)
    effort, effort_live = metrics["control_effort"]["valve_x"], direct["control_effort"]["valve_x"]
    assert effort_live["rms_from_neutral_V"] == pytest.approx(effort["rms_from_neutral_V"], rel=0.02)


def _start_graph(ros_node, tmp_path, *args):
    log = tmp_path / "launch.log"
    launcher = start("pamplate_bringup", "launch", *LOCKSTEP_LAUNCH, *args, env=isolated_env(ros_node.domain_id),
                     log=log)
    up = wait_for(lambda: "[launch] graph is up" in log.read_text() or launcher.poll() is not None,
                  timeout=lockstep_timeout(0.0), spin=ros_node.spin_for)
    assert up and launcher.poll() is None, log.read_text()[-5000:]
    return launcher, log


def test_a_dying_node_stops_the_rest_and_is_named(ros_node, tmp_path):
    launcher, log = _start_graph(ros_node, tmp_path)
    try:
        pids = _pids(log.read_text())
        os.kill(pids["controller"], signal.SIGKILL)
        assert wait_for(lambda: launcher.poll() is not None, timeout=lockstep_timeout(0.0)), log.read_text()[-3000:]
    finally:
        stop(launcher)
    text = log.read_text()
    assert launcher.returncode != 0
    assert "FAILED: node controller died (killed by SIGKILL)" in text
    assert not [name for name, pid in pids.items() if alive(pid)], "processes left behind"


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_a_signal_mid_run_stops_in_order_and_closes_the_bag(ros_node, tmp_path, signum):
    run = tmp_path / "run"
    launcher, log = _start_graph(ros_node, tmp_path, "--record", str(run))
    pids = _pids(log.read_text())
    time.sleep(2.0)
    os.killpg(launcher.pid, signum)
    try:
        launcher.wait(timeout=lockstep_timeout(0.0))  # the report's figures: minutes at load 20
    finally:
        code = stop(launcher)
    text = log.read_text()
    assert code == 0, text[-5000:]
    stopped = re.findall(r"\[launch\] stopped (\w+): exit code 0", text)
    assert stopped == ["controller", "reference", "recorder", "simulator"]
    assert not [name for name, pid in pids.items() if alive(pid)], "processes left behind"
    assert (run / "bag" / "metadata.yaml").is_file()
    assert (run / "report" / "metrics.md").is_file()
    experiment = yaml.safe_load((run / "experiment.yaml").read_text())
    assert experiment["git"]["commit"] and "plant.yaml" in " ".join(experiment["nodes"]["controller"]["params_files"])


def test_the_readme_demo_command(ros_node, tmp_path):
    """scripts/demo.sh, shortened: stabilized, then the circle; says where the bag and report are."""
    env = isolated_env(ros_node.domain_id, PAMPLATE_RUNS=str(tmp_path))
    duration = 11.0  # [s] simulated: the circle starts at 10 s
    demo = subprocess.run([str(ROOT / "scripts" / "demo.sh"), *LOCKSTEP_LAUNCH, "--duration", str(duration)], env=env,
                          capture_output=True, text=True, timeout=lockstep_timeout(duration), start_new_session=True)
    assert demo.returncode == 0, demo.stdout[-5000:] + demo.stderr[-2000:]
    (run,) = tmp_path.glob("*-demo")
    assert f"bag:     {run}/bag" in demo.stdout
    assert f"report:  {run}/report/metrics.md" in demo.stdout
    assert "| settling time (to 5 mm) |" in demo.stdout
    metrics = yaml.safe_load((run / "report" / "metrics.json").read_text())
    assert metrics["settling"]["settled"] and metrics["settling"]["cause"].startswith("place_ball")
    assert (run / "report" / "figures" / "overview.png").stat().st_size > 10_000


def test_a_scenario_on_a_randomised_plant_reports_which_plant_it_was(ros_node, tmp_path):
    """config/experiments.yaml's random_plant, shortened: the report names the drawn plant."""
    from pamplate_sim.plant import load_plant_params
    from pamplate_sim.randomize import simulator_plant

    run, log = tmp_path / "run", tmp_path / "launch.log"
    duration = 3.0  # [s] simulated
    launcher = start("pamplate_bringup", "launch", *LOCKSTEP_LAUNCH, "--scenario", "random_plant", "--duration",
                     str(duration), "--record", str(run), env=isolated_env(ros_node.domain_id), log=log)
    try:
        assert wait_for(lambda: launcher.poll() is not None, timeout=lockstep_timeout(duration),
                        spin=ros_node.spin_for)
    finally:
        code = stop(launcher)
    assert code == 0, log.read_text()[-5000:]
    metrics = yaml.safe_load((run / "report" / "metrics.json").read_text())
    expected = simulator_plant(load_plant_params(CONFIG / "plant.yaml"), 7)
    assert metrics["plant"] == {"name": "randomised plant of seed 7", "values": expected.values}
    assert set(metrics["end_stops"]) == {"x", "y"}
    text = (run / "report" / "metrics.md").read_text()
    assert "Simulated: randomised plant of seed 7." in text and "| effects.end_stop |" in text
    assert "## End stops" in text
