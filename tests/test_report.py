"""The experiment report: metrics with known answers, bag metrics equal to direct ones, figures.

A synthetic run with closed-form answers: the ball is placed 100 mm off centre at
t = 1 s and returns as exp(-t/0.4 s) (settling to 5 mm in 0.4 ln 20 = 1.198 s, no
overshoot); from t = 6 s the reference is a 50 mm circle of period 5 s and the ball
follows it 0.1 s late (tracking error 2 r sin(pi 0.1/5) = 6.28 mm); the valves swing
2 V around neutral; the controller reports a lifted ball for 0.5 s.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pamplate_topics as T
import pytest
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from pamplate_bringup.bag_reader import read_bag
from pamplate_bringup.bag_writer import BagWriter, offered_qos, typestore_with
from pamplate_bringup.experiment_data import ExperimentBuilder
from pamplate_bringup.recorder_node import type_name
from pamplate_bringup.report import ReportError, write_report
from pamplate_bringup.report import main as report_main
from rclpy.serialization import serialize_message
from ros_processes import executable, share
from sensor_msgs.msg import Imu

from pamplate_bringup import analysis
from pamplate_msgs.msg import ControllerStatus, PlateState, Reference, Touchscreen, ValveCommand

T0 = 1_800_000_000 * 10**9
TAU, E0, RADIUS, PERIOD, LAG = 0.4, (0.08, -0.06), 0.05, 5.0, 0.1
PLACE_AT, CIRCLE_AT, END = 1.0, 6.0, 12.0
#: state/true messages (100 Hz) flagged at the theta_x end stop: 0.30 s from 8 s, then 0.05 s from 9 s.
END_STOP_X = {*range(800, 830), *range(900, 905)}
PLANT = ("randomised plant of seed 7", {"randomize_seed": "7", "plant.ball_mass": "0.0712 (x1.061)"})


def _stamp(t: float) -> Time:
    ns = T0 + round(t * 1e9)
    return Time(sec=ns // 10**9, nanosec=ns % 10**9)


def _reference(t: float) -> tuple[float, float, float, float]:
    if t < CIRCLE_AT:
        return 0.0, 0.0, 0.0, 0.0
    w = 2 * math.pi / PERIOD
    s = t - CIRCLE_AT
    c, s_ = math.cos(w * s), math.sin(w * s)
    return RADIUS * c, RADIUS * s_, -RADIUS * w * s_, RADIUS * w * c


def _ball(t: float) -> tuple[float, float]:
    if t < PLACE_AT:
        return 0.0, 0.0
    if t < CIRCLE_AT + LAG:
        decay = math.exp(-(t - PLACE_AT) / TAU)
        return E0[0] * decay, E0[1] * decay
    x, y, _, _ = _reference(t - LAG)
    return x, y


def _event(t: float, name: str, message: str) -> DiagnosticArray:
    return DiagnosticArray(header=_stamp_header(t), status=[DiagnosticStatus(
        name=name, message=message, hardware_id="launcher", values=[KeyValue(key="x", value="0.08")])])


def _stamp_header(t):
    from std_msgs.msg import Header

    return Header(stamp=_stamp(t), frame_id="plate")


def synthetic_messages() -> list[tuple[str, object, int]]:
    """(topic, message, receive time [ns]) of the whole run, in time order."""
    out = []
    for k in range(int(END * 100) + 1):
        t = k / 100
        header = _stamp_header(t)
        x, y = _ball(t)
        rx, ry, rvx, rvy = _reference(t)
        stop = k in END_STOP_X
        out.append(("/state/true", PlateState(header=header, x=x, y=y, theta_x=0.01 * math.sin(t),
                                               at_end_stop_x=stop), t))
        out.append(("/state/estimate", PlateState(header=header, x=x + 1e-3, y=y, theta_x=0.01 * math.sin(t)), t))
        out.append(("/reference", Reference(header=header, trajectory="center" if t < CIRCLE_AT else "circle",
                                            x=rx, y=ry, x_dot=rvx, y_dot=rvy), t))
        out.append(("/valve_command", ValveCommand(header=header, valve_x=5.0 + 2.0 * math.sin(2 * math.pi * t),
                                                   valve_y=5.0, sequence=k), t))
        lifted = 3.0 <= t < 3.5
        out.append(("/controller/status", ControllerStatus(
            header=header, controller="lqr",
            mode=ControllerStatus.MODE_FAILSAFE if lifted else ControllerStatus.MODE_ACTIVE,
            faults=ControllerStatus.FAULT_BALL_LIFTED if lifted else 0,
            message="ball lifted" if lifted else ""), t))
    for k in range(int(END * 200) + 1):
        t = k / 200
        x, y = _ball(t)
        out.append(("/touchscreen", Touchscreen(header=_stamp_header(t), touching=True, x=x, y=y), t))
    for k in range(int(END) + 1):
        level = DiagnosticStatus.WARN if k == 4 else DiagnosticStatus.OK
        plant = DiagnosticStatus(name="simulator: simulated plant", message=PLANT[0],
                                 values=[KeyValue(key=key, value=value) for key, value in PLANT[1].items()])
        out.append(("/diagnostics", DiagnosticArray(header=_stamp_header(k), status=[DiagnosticStatus(
            level=level, name="simulator", message="command stale" if k == 4 else "ok"), plant]), float(k)))
    out.append(("/experiment/event", _event(PLACE_AT, "place_ball", "place_ball(x=0.08, y=-0.06)"), PLACE_AT))
    out.append(("/experiment/event", _event(CIRCLE_AT, "set_parameters", "trajectory=circle"), CIRCLE_AT))
    out.sort(key=lambda item: item[2])
    return [(topic, msg, T0 + round(t * 1e9)) for topic, msg, t in out]


TOPICS = {f"/{t.name}".replace("//", "/"): t for t in T.ALL}


def synthetic_bag(path: Path, close: bool = True) -> Path:
    """The synthetic run written as a bag the way the recorder writes one."""
    store = typestore_with([("pamplate_msgs", share("pamplate_msgs") / "msg")])
    writer = BagWriter(path, store, chunk_period=1e-3)
    connections = {name: writer.add_topic(name, type_name(t.type), [offered_qos(t.qos)]) for name, t in TOPICS.items()}
    for topic, msg, ns in synthetic_messages():
        writer.write(connections[topic], ns, serialize_message(msg))
    writer.flush()
    if close:
        writer.close()
    return path


@pytest.fixture(scope="module")
def bag(tmp_path_factory):
    return synthetic_bag(tmp_path_factory.mktemp("synthetic") / "bag")


def _direct_metrics():
    builder = ExperimentBuilder()
    for topic, msg, ns in synthetic_messages():
        builder.add(topic, msg, ns)
    return analysis.metrics(builder.build())


def test_metrics_have_the_closed_form_answers():
    m = _direct_metrics()
    settling = m["settling"]
    assert settling["cause"].startswith("place_ball")
    assert settling["initial_deviation_m"] == pytest.approx(math.hypot(*E0))
    assert settling["settling_time_s"] == pytest.approx(TAU * math.log(math.hypot(*E0) / 0.005), abs=0.011)
    assert settling["overshoot_percent"] == pytest.approx(0.0, abs=1e-9)
    assert settling["steady_state_error_m"] < 1e-4
    expected = 2 * RADIUS * math.sin(math.pi * LAG / PERIOD)
    assert m["tracking"]["rms_error_m"] == pytest.approx(expected, rel=1e-3)
    assert m["tracking"]["max_error_m"] == pytest.approx(expected, rel=1e-3)
    assert m["tracking"]["counted_s"] == pytest.approx(END - CIRCLE_AT - 2.0, abs=0.011)
    assert m["control_effort"]["valve_x"]["rms_from_neutral_V"] == pytest.approx(math.sqrt(2), rel=1e-2)
    assert m["control_effort"]["valve_x"]["max_from_neutral_V"] == pytest.approx(2.0, rel=1e-3)
    assert m["control_effort"]["valve_y"]["rms_from_neutral_V"] == 0.0
    assert m["faults"]["controller"]["ball_lifted"]["duration_s"] == pytest.approx(0.5, abs=0.011)
    assert m["faults"]["controller"]["ball_lifted"]["first_s"] == pytest.approx(3.0, abs=1e-6)
    assert m["faults"]["modes"]["failsafe"] == pytest.approx(0.5 / END, abs=2e-3)
    assert [d["message"] for d in m["faults"]["diagnostics"]] == ["command stale"]
    assert m["faults"]["controller_messages"] == [{"message": "ball lifted", "first_s": 3.0, "times": 1}]
    assert m["rates"]["touchscreen"]["rate_hz"] == pytest.approx(200.0, rel=1e-6)
    assert m["rates"]["valve_command"]["rate_hz"] == pytest.approx(100.0, rel=1e-6)
    assert m["estimation_rms_error"]["x"] == pytest.approx(1e-3, rel=1e-6)
    assert m["estimation_rms_error"]["y"] == pytest.approx(0.0, abs=1e-12)
    assert [p["kind"] for p in m["phases"]] == ["hold", "hold", "track"]
    assert m["end_stops"]["x"] == {"contacts": 2, "time_s": pytest.approx(0.35), "first_s": pytest.approx(8.0)}
    assert m["end_stops"]["y"] == {"contacts": 0, "time_s": 0.0, "first_s": None}
    assert m["plant"] == {"name": PLANT[0], "values": PLANT[1]}


def test_metrics_from_the_bag_equal_the_direct_ones(bag):
    data, _ = read_bag(bag)
    from_bag = analysis.metrics(data)
    direct = _direct_metrics()
    assert json.dumps(from_bag, sort_keys=True) == json.dumps(direct, sort_keys=True)


def test_report_writes_figures_and_metrics(bag, tmp_path):
    written = write_report(bag, tmp_path / "report")
    figures = sorted(p.name for p in written.figures.iterdir())
    for name in ("overview", "path", "position", "velocity", "valves", "estimate"):
        assert f"{name}.png" in figures and f"{name}.pdf" in figures
    for path in written.figures.iterdir():
        assert path.stat().st_size > 10_000, path
        head = path.read_bytes()[:8]
        assert head.startswith(b"\x89PNG") if path.suffix == ".png" else head.startswith(b"%PDF")
    assert json.loads(written.json.read_text())["tracking"]["rms_error_m"] == pytest.approx(
        written.metrics["tracking"]["rms_error_m"])
    text = written.markdown.read_text()
    for section in ("## Stabilization", "## Tracking", "## Control effort", "## Rates", "## Faults", "ball_lifted"):
        assert section in text
    stops = text.split("## End stops")[1].split("## ")[0]
    assert "**The plate touched its end stops**" in stops and "| theta_x | 2 | 0.350 | 8.00 |" in stops
    assert "theta_y" not in stops
    assert "Simulated: randomised plant of seed 7." in text and "| plant.ball_mass | 0.0712 (x1.061) |" in text


def test_figure_shows_data_not_an_empty_frame(bag, tmp_path):
    """The path figure's pixels vary (lines drawn), a blank canvas would be uniform."""
    import matplotlib.image as mpimg

    written = write_report(bag, tmp_path / "report")
    pixels = mpimg.imread(written.figures / "path.png")
    assert pixels.std() > 0.05
    assert len(np.unique(pixels.reshape(-1, pixels.shape[-1]), axis=0)) > 50


def test_settling_time_and_overshoot_functions():
    t = np.linspace(0, 5, 5001)
    assert analysis.settling_time(t, 0.1 * np.exp(-t), 0.005) == pytest.approx(math.log(20), abs=1e-3)
    assert math.isnan(analysis.settling_time(t, np.full_like(t, 0.01), 0.005))
    assert analysis.settling_time(t, np.zeros_like(t), 0.005) == 0.0
    # 100 mm along x, swinging 20 mm past the reference, then back: 20 % overshoot.
    x = np.interp(t, [0, 1, 2, 5], [0.1, -0.02, 0.0, 0.0])
    past, fraction = analysis.overshoot(np.column_stack([x, np.zeros_like(x)]))
    assert past == pytest.approx(0.02) and fraction == pytest.approx(0.2)


def test_report_cli(bag, tmp_path, capsys):
    assert report_main([str(bag), "--out", str(tmp_path / "out")]) == 0
    assert (tmp_path / "out" / "metrics.md").is_file()
    assert report_main([str(tmp_path / "nothing")]) == 1
    assert "not a bag" in capsys.readouterr().err
    assert executable("pamplate_bringup", "report").is_file()


def test_the_launchers_start_event_is_time_zero():
    """Data before the graph was up (start-up transients) stay out of the metrics."""
    builder = ExperimentBuilder()
    for topic, msg, ns in synthetic_messages():
        builder.add(topic, msg, ns)
    builder.add("/experiment/event", _event(0.5, "start", "graph up"), T0 + 500_000_000)
    data = builder.build()
    assert data.t0 == T0 + 500_000_000
    assert [e.name for e in data.events] == ["place_ball", "set_parameters"]
    assert data.series["true"].t[0] == 0.0 and data.receive_times["touchscreen"][0] == 0.0
    assert data.reference_names == [(0.0, "center"), (CIRCLE_AT - 0.5, "circle")]
    m = analysis.metrics(data)
    assert m["settling"]["start_s"] == pytest.approx(PLACE_AT - 0.5)
    assert m["settling"]["settling_time_s"] == pytest.approx(_direct_metrics()["settling"]["settling_time_s"])
    assert m["rates"]["touchscreen"]["count"] == int((END - 0.5) * 200) + 1


def test_the_launchers_stop_event_ends_the_experiment():
    """What follows the stop (nodes shutting down, the ball rolling off) stays out too."""
    stop_at = 10.0
    builder = ExperimentBuilder()
    for topic, msg, ns in synthetic_messages():
        builder.add(topic, msg, ns)
    builder.add("/experiment/event", _event(stop_at, "stop", "experiment over"), T0 + round(stop_at * 1e9))
    data = builder.build()
    assert [e.name for e in data.events] == ["place_ball", "set_parameters"]
    assert data.series["true"].t[-1] == stop_at and data.receive_times["touchscreen"][-1] == stop_at
    m = analysis.metrics(data)
    assert m["rates"]["touchscreen"]["count"] == int(stop_at * 200) + 1
    full = _direct_metrics()
    assert m["settling"]["settling_time_s"] == pytest.approx(full["settling"]["settling_time_s"])


def test_a_bag_without_the_needed_topics_gives_a_clear_error(tmp_path):
    store = typestore_with([("pamplate_msgs", share("pamplate_msgs") / "msg")])
    writer = BagWriter(tmp_path / "bag", store)
    imu = writer.add_topic("/imu", "sensor_msgs/msg/Imu", [offered_qos(T.SENSOR)])
    writer.write(imu, T0, serialize_message(Imu()))
    writer.close()
    with pytest.raises(ReportError, match="no ball position"):
        write_report(tmp_path / "bag", tmp_path / "report")
    empty = BagWriter(tmp_path / "empty", store)
    empty.close()
    with pytest.raises(ReportError, match="no messages"):
        write_report(tmp_path / "empty", tmp_path / "report2")


def test_a_run_whose_ball_never_touched_still_gets_its_report(tmp_path):
    # On the rig (no ground truth) a ball lost before the experiment's start leaves only
    # touchscreen samples with touching false: no settling, no tracking, but no crash.
    store = typestore_with([("pamplate_msgs", share("pamplate_msgs") / "msg")])
    writer = BagWriter(tmp_path / "bag", store)
    connections = {name: writer.add_topic(name, type_name(t.type), [offered_qos(t.qos)]) for name, t in TOPICS.items()}
    builder = ExperimentBuilder()
    for topic, msg, ns in synthetic_messages():
        if topic == "/state/true":
            continue
        if topic == "/touchscreen":
            msg.touching = False
        builder.add(topic, msg, ns)
        writer.write(connections[topic], ns, serialize_message(msg))
    writer.close()
    result = analysis.metrics(builder.build())
    assert result["position_source"] == "touchscreen"
    assert result["settling"] == {} and result["tracking"] == {}
    assert result["duration_s"] == pytest.approx(END, abs=0.02)
    written = write_report(tmp_path / "bag", tmp_path / "report")
    assert written.markdown.exists() and written.metrics["settling"] == {}
