"""The ``calibrate`` tool against the emulated Arduino, with the user's answers scripted
on stdin: it finds a screen whose gains and offsets are off and a gyro bias, and
writes them into a copy of config/driver.yaml, comments kept."""

import re
import subprocess
import threading
from dataclasses import replace

import numpy as np
import pytest
import yaml
from pamplate_driver.calibrate import Session
from pamplate_driver.calibration import ImuCalibration, TouchscreenCalibration, fit_residual
from pamplate_driver.link import LinkConfig
from pamplate_driver.protocol import FLAG_TOUCHING, Sensor
from pamplate_runtime.params_files import node_key
from pamplate_sim.emulated_arduino import EmulatedArduino, Rig, default_rig
from pamplate_sim.plant import STATE_SIZE
from pamplate_sim.sensors import TouchscreenModel
from ros_processes import CONFIG, DEVICE_PRIORITY, executable, isolated_env

GYRO_LSB = 131.0 * 180.0 / 3.141592653589793  # per rad/s


@pytest.fixture
def miscalibrated(tmp_path):
    """An emulated rig whose screen reads 8 % short on x, 5 % long on y, off-centre."""
    nominal = default_rig(seed=4)
    touch = replace(nominal.touch.config, x_gain=0.92, y_gain=1.05, x_offset_counts=14.0, y_offset_counts=-9.0)
    rig = Rig(nominal.params, touch, nominal.imu.config, seed=4)
    with EmulatedArduino(tmp_path / "ttyEMU", rig, priority=DEVICE_PRIORITY) as arduino:
        yield arduino, rig


def read_prompts(process, arduino, transcript):
    """Play the user: put the ball on each mark the tool names, then hold the plate still."""
    for line in process.stdout:
        transcript.append(line)
        if "press Enter" not in line:
            continue
        numbers = re.search(r"x=([-+.\d]+) m, y=([-+.\d]+) m", line)
        if numbers:
            arduino.place_ball(float(numbers[1]), float(numbers[2]), hold=True)
        else:  # "hold the plate still": the ball off the screen, plate level and still
            arduino.place_ball(0.5, 0.5, hold=True)
        process.stdin.write("\n")
        process.stdin.flush()


def run_calibrate(config, arduino):
    process = subprocess.Popen(
        [str(executable("pamplate_driver", "calibrate")), "--config", str(config), "--port", str(arduino.link),
         "--samples", "60", "--still-seconds", "1.5"],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=isolated_env())
    transcript = []
    player = threading.Thread(target=read_prompts, args=(process, arduino, transcript))
    player.start()
    code = process.wait(timeout=60)
    player.join(timeout=5)
    return code, "".join(transcript) + process.stderr.read()


def test_calibrate_fits_the_screen_and_the_gyro_bias_and_writes_the_yaml(tmp_path, miscalibrated):
    arduino, rig = miscalibrated
    config = tmp_path / "driver.yaml"
    config.write_text((CONFIG / "driver.yaml").read_text())
    before = yaml.safe_load(config.read_text())[node_key("driver")]["ros__parameters"]
    marks = set(zip(before["touchscreen"]["corner_x"], before["touchscreen"]["corner_y"], strict=True))

    code, output = run_calibrate(config, arduino)
    assert code == 0, output
    assert output.count("press Enter") == 5  # four marks, then the plate held still
    prompted = {(float(x), float(y)) for x, y in re.findall(r"x=([-+.\d]+) m, y=([-+.\d]+) m", output)}
    assert prompted == marks

    text = config.read_text()
    assert "# Raw readings at those marks" in text  # the file's comments are kept
    after = yaml.safe_load(text)[node_key("driver")]["ros__parameters"]
    assert after["serial"] == before["serial"] and after["commands"] == before["commands"]
    touch = TouchscreenCalibration.from_mapping(after["touchscreen"])
    assert touch.corner_x_raw != TouchscreenCalibration.from_mapping(before["touchscreen"]).corner_x_raw
    assert fit_residual(touch) < 1e-3
    # The fitted map puts raw readings of this screen back where the ball was (nominal would be mm off).
    screen = TouchscreenModel(rig.touch.config, rig.params, np.random.default_rng(9))
    for x, y in [(0.0, 0.0), (0.12, -0.1), (-0.15, 0.08)]:
        state = np.zeros((1, STATE_SIZE))
        state[0, 0], state[0, 2] = x, y
        readings = [screen.sample(state, state) for _ in range(50)]
        x_raw = sum(float(r.x_raw[0]) for r in readings) / 50
        y_raw = sum(float(r.y_raw[0]) for r in readings) / 50
        assert touch.to_metres(x_raw, y_raw) == pytest.approx((x, y), abs=1e-3)
    nominal = TouchscreenCalibration.from_mapping(before["touchscreen"])
    assert abs(nominal.to_metres(x_raw, y_raw)[0] - (-0.15)) > 0.01
    # Gyro bias: the simulated residual bias (config/simulator.yaml), in LSB.
    imu = ImuCalibration.from_mapping(after["imu"])
    expected = [b * GYRO_LSB for b in rig.imu.config.gyro_bias]
    assert imu.gyro_bias == pytest.approx(expected, abs=1.5)


def test_a_reading_sampled_before_the_answer_is_left_out_however_late_it_arrives():
    """The user answers at host time 1 s. A frame sampled 1 ms earlier, with the ball still
    elsewhere, arrives 30 ms late; it must not count among the readings on the mark."""
    serial = yaml.safe_load((CONFIG / "driver.yaml").read_text())[node_key("driver")]["ros__parameters"]["serial"]
    session = Session(LinkConfig.from_mapping(serial))  # never started: frames are fed by hand
    board_start_ns = 200_000_000  # host time at the board's micros() = 0

    def arrive(sampled_ns: int, latency_ns: int, x_raw: int) -> None:
        us = (sampled_ns - board_start_ns) // 1000
        frame = Sensor(us, us + 1000, us + 1000, x_raw, 500, 300, FLAG_TOUCHING, 0, 0, 0, 0, 0, 16384, 0)
        session._on_frame(0, frame, sampled_ns + 1_000_000 + latency_ns)

    for sampled_ns in range(board_start_ns, 995_000_000, 5_000_000):
        arrive(sampled_ns, 200_000, x_raw=525)  # the ball at the centre
    answered_ns = 1_000_000_000
    arrive(answered_ns - 1_000_000, 30_000_000, x_raw=525)  # on its way at the answer
    for sampled_ns in range(answered_ns + 4_000_000, answered_ns + 30_000_000, 5_000_000):
        arrive(sampled_ns, 200_000, x_raw=107)  # on the mark
    frames = session.collect(5, timeout=0.5, sampled_after_ns=answered_ns)
    assert [f.x_raw for f in frames] == [107] * 5


def test_calibrate_fails_clearly_without_a_board(tmp_path):
    config = tmp_path / "driver.yaml"
    config.write_text((CONFIG / "driver.yaml").read_text())
    result = subprocess.run(
        [str(executable("pamplate_driver", "calibrate")), "--config", str(config), "--port", str(tmp_path / "none"),
         "--connect-timeout", "1"], capture_output=True, text=True, timeout=60, env=isolated_env())
    assert result.returncode == 1
    assert "no HELLO" in result.stderr
    assert config.read_text() == (CONFIG / "driver.yaml").read_text()
