"""The firmware's binary in simavr on simulated time (tests/firmware_board.py): boot,
the sensor stream, the touchscreen against the resistor model, the MPU6050, the valve
PWM, and both watchdogs (docs/protocol.md, docs/driver.md, docs/firmware.md)."""

from __future__ import annotations

import statistics

import firmware_board as fb
import pytest

from pamplate_driver import protocol as p

NEUTRAL_COMPARE = 4000  # 5000 mV of 10000 on 8000 steps
X_OHM, Y_OHM = 600.0, 400.0  # the harness's plates
PERIOD_US = 5000


@pytest.fixture
def board():
    with fb.Board(fb.built()) as b:
        yield b


def hellos(frames):
    return fb.of_type(frames, p.Hello)


def sensors(frames):
    return fb.of_type(frames, p.Sensor)


def test_boot_sends_a_delimiter_then_hello_within_a_millisecond(board):
    out = board.run(3000)  # HELLO's 32 bytes take 1.3 ms on the line
    assert board.first_byte_us < 1000
    assert out[0] == 0  # ends any half frame the host holds from before the reset
    frames = list(board.decoder.feed(out))
    assert frames and isinstance(frames[0][1], p.Hello) and frames[0][0] == 0
    hello = frames[0][1]
    assert (hello.protocol_version, hello.firmware, hello.reset_cause) == (1, "pamplate-mega 1.0.0", 1)  # PORF
    assert (hello.sensor_period_us, hello.command_timeout_ms) == (5000, 100)


def test_sensor_frames_come_at_200_hz_in_sequence_with_y_about_a_millisecond_after_x(board):
    frames = board.frames(1_000_000)
    samples = sensors(frames)
    assert len(samples) in (199, 200)
    assert 9 <= len(fb.of_type(frames, p.Status)) <= 11
    assert board.decoder.counters.dropped == 0 and board.decoder.counters.errors == 0
    assert [s for s, _ in frames] == list(range(len(frames)))
    periods = [b.x_time_us - a.x_time_us for a, b in zip(samples, samples[1:], strict=False)]
    assert statistics.mean(periods) == pytest.approx(PERIOD_US, abs=5)
    assert max(abs(t - PERIOD_US) for t in periods) < 150
    spacing = [s.y_time_us - s.x_time_us for s in samples]
    assert 850 <= min(spacing) and max(spacing) <= 1100, (min(spacing), max(spacing))
    assert all(s.x_time_us < s.y_time_us < s.imu_time_us for s in samples)


def model_counts(xf: float, yf: float, contact_ohm: float) -> tuple[int, int, int]:
    """What the firmware must report for the harness's plates (independent of its C)."""
    x_mv, y_mv = 5000 * xf, 5000 * yf
    current = 5000 / (Y_OHM * yf + contact_ohm + X_OHM * (1 - xf))  # Y- high through both plates to X+
    z1, z2 = current * X_OHM * (1 - xf), 5000 - current * Y_OHM * yf
    pressure = 1023 - (fb.expected_counts(z2) - fb.expected_counts(z1))
    return fb.expected_counts(x_mv), fb.expected_counts(y_mv), pressure


@pytest.mark.parametrize("xf, yf, contact_ohm", [(0.5, 0.5, 300), (0.1, 0.85, 800), (0.93, 0.07, 150),
                                                  (0.3, 0.6, 5000)])
def test_touchscreen_readings_follow_the_resistor_model(board, xf, yf, contact_ohm):
    board.touch(xf, yf, contact_ohm)
    sample = sensors(board.frames(20_000))[-1]
    x, y, pressure = model_counts(xf, yf, contact_ohm)
    assert abs(sample.x_raw - x) <= 1 and abs(sample.y_raw - y) <= 1
    assert abs(sample.pressure_raw - pressure) <= 2
    assert sample.touching == (sample.pressure_raw >= 100)


def test_a_lifted_ball_reads_zero_pressure_and_no_touch(board):
    board.lift()
    sample = sensors(board.frames(20_000))[-1]
    assert sample.pressure_raw == 0 and not sample.touching


def test_each_conversion_waits_for_the_plates_to_settle_x_then_y_then_pressure(board):
    board.touch(0.3, 0.7, 400)
    board.run(20_000)
    board.conversions()  # drop the boot cycles
    board.run(PERIOD_US * 4)
    log = board.conversions()
    x_drive, y_drive, z_drive = 0x13, 0x4C, 0x89  # DDRF | PORTF << 4: X+ high X- low; Y+ high Y- low; Y- high X+ low
    cycle = [(2, x_drive)] * 5 + [(0, y_drive)] * 5 + [(1, z_drive), (2, z_drive)]
    assert [(c.channel, c.config) for c in log[: 4 * len(cycle)]] == cycle * 4
    assert min(c.settled_us for c in log) >= 100  # SETTLE_US, against a 10 us plate time constant
    assert {c.mv for c in log if c.config == x_drive} == {1500}  # settled: the exact plate voltage


def test_imu_is_configured_and_its_registers_reach_the_sensor_frame(board):
    board.mpu((-1638, 820, 16384), (-131, 262, 5))
    sample = sensors(board.frames(20_000))[-1]
    assert sample.imu_valid
    assert (sample.accel_x, sample.accel_y, sample.accel_z) == (-1638, 820, 16384)
    assert (sample.gyro_x, sample.gyro_y, sample.gyro_z) == (-131, 262, 5)
    regs = board.imu()
    assert (regs["pwr_mgmt_1"], regs["config"], regs["smplrt_div"], regs["gyro_config"], regs["accel_config"]) == (
        1, 3, 4, 0, 0)


def test_imu_absent_at_boot_then_plugged_unplugged_and_replugged():
    with fb.Board(fb.built(), imu=False) as board:
        frames = board.frames(200_000)
        assert not any(s.imu_valid for s in sensors(frames))
        assert any(f.code == p.FAULT_IMU_BUS for f in fb.of_type(frames, p.Fault))
        board.mpu((0, 0, 16384), (10, 20, 30))
        board.plug_imu(True)
        frames = board.until(lambda seen: any(s.imu_valid for s in sensors(seen)), 1_100_000, 10_000)
        assert sensors(frames)[-1].gyro_x == 10  # re-initialised (a fresh chip sleeps and reads 0)
        board.plug_imu(False)
        frames = board.frames(20_000)
        assert not sensors(frames)[-1].imu_valid
        assert any(f.code == p.FAULT_IMU_BUS for f in fb.of_type(frames, p.Fault))
        board.plug_imu(True)
        frames = board.until(lambda seen: any(s.imu_valid for s in sensors(seen)), 1_100_000, 10_000)
        assert sensors(frames)[-1].gyro_z == 30
        assert board.imu()["pwr_mgmt_1"] == 1


def test_valves_are_neutral_from_power_on_until_the_first_command(board):
    board.run(1000)
    board.pwm()  # start measuring once the PWM runs
    frames = board.frames(200_000)
    pwm = board.pwm()
    assert (pwm["ocr1a"], pwm["ocr1b"], pwm["icr1"]) == (NEUTRAL_COMPARE, NEUTRAL_COMPARE, 7999)
    assert pwm["duty_a"] == pytest.approx(0.5, abs=2e-4) and pwm["duty_b"] == pytest.approx(0.5, abs=2e-4)
    assert all(s.flags & p.FLAG_COMMAND_TIMEOUT for s in sensors(frames))


@pytest.mark.parametrize("x_mv, y_mv", [(0, 10000), (2500, 7500), (6250, 4999), (10000, 0)])
def test_a_command_sets_both_duties(board, x_mv, y_mv):
    board.run(2000)
    board.send_frame(p.Command(x_mv, y_mv, 77))
    board.run(10_000)
    board.pwm()
    for _ in range(8):  # keep the command watchdog fed while the duty is measured
        board.send_frame(p.Command(x_mv, y_mv, 77))
        frames = board.frames(10_000)
    pwm = board.pwm()
    for mv, duty, compare in ((x_mv, pwm["duty_a"], pwm["ocr1a"]), (y_mv, pwm["duty_b"], pwm["ocr1b"])):
        if mv == 10000:  # compare = TOP: constant high on the chip; simavr 1.6 drives that pin low
            assert compare == pwm["icr1"]
        else:
            assert duty == pytest.approx(mv / 10000, abs=2 / fb.PWM_STEPS)
    status = fb.of_type(frames, p.Status) or fb.of_type(board.frames(100_000), p.Status)
    assert (status[-1].valve_x_mv, status[-1].valve_y_mv) == (x_mv, y_mv)
    assert sensors(frames)[-1].command_sequence == 77 and not sensors(frames)[-1].flags & p.FLAG_COMMAND_TIMEOUT


def neutral_after(board, step_us: float = 500.0, limit_us: float = 400_000.0) -> tuple[float, list]:
    """[us] until both compare registers are back at neutral, and the frames meanwhile."""
    start, frames = board.time_us, []
    while board.time_us - start < limit_us:
        frames += board.frames(step_us)
        pwm = board.pwm()
        if pwm["ocr1a"] == pwm["ocr1b"] == NEUTRAL_COMPARE:
            return board.time_us - start, frames
    raise AssertionError("the valves never went neutral")


@pytest.mark.parametrize("timeout_ms", [100, 40])
def test_command_watchdog_returns_to_neutral_within_the_timeout_and_one_cycle(board, timeout_ms):
    board.run(2000)
    board.send_frame(p.Config(timeout_ms, 100))
    board.run(5000)
    board.send_frame(p.Command(9000, 1000, 3))
    while board.pwm()["ocr1a"] != 7200:  # applied when the loop has read it
        board.frames(100)
    elapsed, frames = neutral_after(board)
    frames += board.frames(2000)  # the FAULT frame on the line
    assert timeout_ms * 1000 < elapsed <= (timeout_ms + 1) * 1000 + PERIOD_US + 500
    faults = [f for f in fb.of_type(frames, p.Fault) if f.code == p.FAULT_COMMAND_TIMEOUT]
    assert len(faults) == 1 and timeout_ms < faults[0].detail <= timeout_ms + 7


@pytest.mark.parametrize("interrupts", [True, False])
def test_hardware_watchdog_resets_a_hung_firmware_with_the_valves_neutral(board, interrupts):
    board.run(2000)
    for _ in range(3):
        board.send_frame(p.Command(9000, 1000, 3))
        board.run(5000)
    board.hang(interrupts)
    hung, resets = board.time_us, board.resets
    elapsed, _ = neutral_after(board)
    if interrupts:  # the watchdog interrupt sets neutral at its first time-out (0.128 s)
        assert 125_000 < elapsed < 132_000
        assert board.resets == resets
    frames = board.until(hellos, 300_000)
    assert board.resets == resets + 1
    assert 255_000 < board.time_us - hung < 260_000  # reset at the second time-out, HELLO ~1 ms later
    assert hellos(frames)[0].reset_cause == 8  # WDRF (no bootloader: MCUSR itself)
    pwm = board.pwm()
    assert pwm["ocr1a"] == pwm["ocr1b"] == NEUTRAL_COMPARE
