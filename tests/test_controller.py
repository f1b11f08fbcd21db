"""Control loop without ROS: the fail-safe decisions, saturation, parameter validation."""

from dataclasses import replace

import numpy as np
import pytest
from pamplate_control.config import ControllerConfig, build_loop, load_controller_config, read_controller_parameters
from pamplate_control.law import LqrLaw
from pamplate_sim.plant import load_plant_params
from ros_processes import CONFIG

from pamplate_control import control_loop, failsafe

PARAMS = load_plant_params(CONFIG / "plant.yaml")
CONFIG_DEFAULT = load_controller_config(CONFIG / "controller.yaml")
PERIOD = CONFIG_DEFAULT.period
NEUTRAL = PARAMS.valve_neutral_voltage


class FakeRig:
    """Feeds a loop level-plate samples of a ball at rest at (x, y), every period."""

    def __init__(self, x=0.03, y=-0.02, config=CONFIG_DEFAULT):
        self.loop = build_loop(PARAMS, config)
        self.t, self.x, self.y = 100.0, x, y
        self.touching, self.touch_on, self.imu_on = True, True, True
        self.touch_value, self.gyro_value, self.accel_value = None, (0.0, 0.0, 0.0), (0.0, 0.0, 9.81)

    def run(self, seconds):
        commands = []
        for _ in range(round(seconds / PERIOD)):
            self.t += PERIOD
            if self.touch_on:
                x, y = self.touch_value or (self.x, self.y)
                if not self.touching:
                    x = y = float("nan")
                self.loop.touchscreen(self.t - 0.003, self.t - 0.002, self.touching, x, y)
            if self.imu_on:
                self.loop.imu(self.t - 0.001, self.gyro_value, self.accel_value)
            commands.append(self.loop.step(self.t))
        return commands


def active_rig():
    rig = FakeRig()
    last = rig.run(0.3)[-1]
    assert last.mode == failsafe.MODE_ACTIVE and last.faults == 0, last.message
    return rig


def test_waits_with_neutral_valves_until_both_sensors_report():
    rig = FakeRig()
    rig.imu_on = False
    command = rig.run(0.1)[-1]
    assert command.mode == failsafe.MODE_WAITING
    assert command.faults & failsafe.FAULT_IMU_STALE
    assert "no IMU data yet" in command.message
    np.testing.assert_array_equal(command.voltage, NEUTRAL)


def test_warm_up_then_active_and_pushing_the_ball_back():
    rig = FakeRig(x=0.03, y=-0.02)
    commands = rig.run(0.3)
    warm = [c for c in commands if c.message == "estimator settling"]
    assert 0 < len(warm) * PERIOD <= CONFIG_DEFAULT.failsafe.warmup + PERIOD
    assert all(np.all(c.voltage == NEUTRAL) for c in warm)
    last = commands[-1]
    assert last.mode == failsafe.MODE_ACTIVE
    # Ball at +x, -y: raise the +x edge, lower the +y edge.
    assert last.voltage[0] > NEUTRAL and last.voltage[1] < NEUTRAL
    assert last.estimate[0] == pytest.approx(0.03, abs=1e-3)


@pytest.mark.parametrize(
    "break_it, fault, text",
    [
        (lambda rig: setattr(rig, "touch_on", False), failsafe.FAULT_TOUCHSCREEN_STALE, "touchscreen data"),
        (lambda rig: setattr(rig, "imu_on", False), failsafe.FAULT_IMU_STALE, "IMU data"),
        (lambda rig: setattr(rig, "touching", False), failsafe.FAULT_BALL_LIFTED, "not touching"),
        (
            lambda rig: setattr(rig, "touch_value", (float("nan"), 0.0)),
            failsafe.FAULT_NON_FINITE,
            "non-finite touchscreen",
        ),
        (lambda rig: setattr(rig, "gyro_value", (float("inf"), 0.0, 0.0)), failsafe.FAULT_NON_FINITE, "non-finite IMU"),
    ],
    ids=["stale touchscreen", "stale IMU", "lifted ball", "NaN position", "Inf gyro"],
)
def test_fault_gives_neutral_valves_and_the_reason_then_resumes(break_it, fault, text):
    rig = active_rig()
    healthy = rig.__dict__.copy()
    break_it(rig)
    commands = rig.run(0.2)
    last = commands[-1]
    assert last.mode == failsafe.MODE_FAILSAFE
    assert last.faults & fault
    assert text in last.message
    np.testing.assert_array_equal(last.voltage, NEUTRAL)
    assert last.estimate is None
    # Stale data takes its timeout to be noticed; the others are caught at once.
    first_neutral = next(i for i, c in enumerate(commands) if c.mode == failsafe.MODE_FAILSAFE)
    assert first_neutral * PERIOD <= CONFIG_DEFAULT.failsafe.touchscreen_timeout + 2 * PERIOD
    rig.__dict__.update({k: healthy[k] for k in ("touch_on", "imu_on", "touching", "touch_value", "gyro_value")})
    resumed = rig.run(0.3)
    assert resumed[-1].mode == failsafe.MODE_ACTIVE and resumed[-1].faults == 0


def test_a_short_sensor_outage_is_coasted_through_without_a_restart():
    """Neutral valves during the gap, then straight back to active: no warm-up, same estimate."""
    rig = active_rig()
    rig.touch_on = rig.imu_on = False
    gap = rig.run(CONFIG_DEFAULT.failsafe.touchscreen_timeout + 0.1)
    assert gap[-1].mode == failsafe.MODE_FAILSAFE
    np.testing.assert_array_equal(gap[-1].voltage, NEUTRAL)
    rig.touch_on = rig.imu_on = True
    back = rig.run(PERIOD)[-1]
    assert back.mode == failsafe.MODE_ACTIVE, back.message
    assert back.estimate[0] == pytest.approx(rig.x, abs=0.01)


def test_a_long_sensor_outage_restarts_the_estimator():
    rig = active_rig()
    rig.touch_on = rig.imu_on = False
    rig.run(control_loop.MAX_COAST + 0.2)
    rig.touch_on = rig.imu_on = True
    back = rig.run(PERIOD)[-1]
    assert back.mode == failsafe.MODE_WAITING and back.message == "estimator settling"
    np.testing.assert_array_equal(back.voltage, NEUTRAL)


def test_non_finite_reference_is_a_fault():
    rig = active_rig()
    rig.loop.reference(rig.t, np.full((5, 2), np.nan))
    command = rig.run(PERIOD)[-1]
    assert command.faults & failsafe.FAULT_NON_FINITE and "non-finite reference" in command.message
    np.testing.assert_array_equal(command.voltage, NEUTRAL)


def test_estimate_off_the_plate_is_a_fault():
    rig = FakeRig(x=0.1, y=0.0)
    rig.run(0.3)
    rig.touch_value = (0.25, 0.0)  # a reading beyond the 0.18 m half width
    command = rig.run(2 * PERIOD)[-1]
    assert command.faults & failsafe.FAULT_BALL_OFF_PLATE
    np.testing.assert_array_equal(command.voltage, NEUTRAL)


def test_command_is_clipped_to_the_valve_range_and_flagged():
    rig = FakeRig(x=0.15, y=0.0)
    rig.loop.set_law(LqrLaw(replace(rig.loop.design, gain=rig.loop.design.gain * 100)))
    command = next(c for c in rig.run(0.3) if c.mode == failsafe.MODE_ACTIVE)
    assert command.voltage[0] == PARAMS.valve_max_voltage
    assert command.saturated[0] and not command.saturated[1]


def test_stale_reference_is_held_without_its_derivatives():
    rig = active_rig()
    derivatives = np.zeros((5, 2))
    derivatives[0], derivatives[1] = (0.05, 0.0), (0.1, 0.0)
    rig.loop.reference(rig.t, derivatives)
    fresh = rig.run(PERIOD)[-1]
    assert fresh.reference_state[0] == pytest.approx(0.05 + 0.1 * PERIOD)  # carried forward to "now"
    stale = rig.run(CONFIG_DEFAULT.failsafe.reference_timeout + 0.05)[-1]
    assert stale.reference_state[0] == pytest.approx(0.05)
    assert stale.reference_state[1] == 0.0
    assert "reference stale" in stale.message


@pytest.mark.parametrize(
    "name, value, reason",
    [
        ("rate", 0.0, "rate must be within 10 to 1000 Hz"),
        ("bryson.voltage", -1.0, "bryson.voltage must be within"),
        ("estimator.touch_position", 0.0, "estimator.touch_position must be within"),
        ("failsafe.imu_timeout", float("nan"), "failsafe.imu_timeout must be within"),
        ("lqr.r", [1.0, 2.0, 3.0], "lqr.r needs 2 diagonal or 4"),
        ("feedforward", 1.0, "feedforward must be true or false"),
        ("bryson.typo", 1.0, "unknown controller parameter"),
        ("mode", "level", "mode must be one of ball, plate"),
    ],
)
def test_bad_parameter_is_refused_naming_it(name, value, reason):
    values = read_controller_parameters(CONFIG / "controller.yaml")
    values[name] = value
    with pytest.raises(ValueError, match=reason):
        ControllerConfig.from_parameters(values)


def test_explicit_weights_override_brysons_rule():
    values = read_controller_parameters(CONFIG / "controller.yaml")
    values["lqr.r"] = [10.0, 10.0]
    config = ControllerConfig.from_parameters(values)
    q, r = config.weights()
    np.testing.assert_array_equal(r, np.diag([10.0, 10.0]))
    np.testing.assert_array_equal(q, CONFIG_DEFAULT.weights()[0])
    values["lqr.r"] = [-1.0, 1.0]
    with pytest.raises(ValueError, match="R must be positive definite"):
        build_loop(PARAMS, ControllerConfig.from_parameters(values))


def test_a_jump_of_the_touchscreen_restarts_the_estimator():
    rig = active_rig()
    rig.x = -0.06  # the ball is put down elsewhere (sim/place_ball, a hand)
    commands = rig.run(0.3)
    restarted = [c for c in commands if c.message.startswith("estimator restarted")]
    assert restarted and all(np.all(c.voltage == NEUTRAL) for c in restarted)
    assert "touchscreen x jumped to -0.060 m" in restarted[0].message
    assert commands[-1].mode == failsafe.MODE_ACTIVE
    assert commands[-1].estimate[0] == pytest.approx(-0.06, abs=1e-3)


PLATE_MODE = replace(CONFIG_DEFAULT, mode="plate")


def test_the_plate_mode_holds_the_plate_level_without_a_touch():
    """mode: plate (no ball): active from the IMU alone, neither a silent touchscreen nor no touch
    is a fault, a touch is not fused; a tilted plate is levelled; a stale IMU is still a fault."""
    rig = FakeRig(config=PLATE_MODE)
    rig.touch_on = False
    assert rig.run(0.3)[-1].mode == failsafe.MODE_ACTIVE
    rig.touch_on, rig.touching = True, False  # the screen reports no touch, as without a ball
    rig.accel_value = (9.81 * np.sin(0.02), 0.0, 9.81)  # the +x edge raised by 0.02 rad
    last = rig.run(0.3)[-1]
    assert last.mode == failsafe.MODE_ACTIVE and last.faults == 0, last.message
    assert last.estimate[4] == pytest.approx(0.02, abs=5e-3)  # the fake plate does not move: the model disagrees
    assert last.voltage[0] < NEUTRAL  # lowers the +x edge
    rig.touching = True  # a touch at (0.03, -0.02): the plate's model has no ball to put it in
    assert np.all(rig.run(0.1)[-1].estimate[:4] == 0.0)
    derivatives = np.zeros((5, 2))
    derivatives[0], derivatives[1] = (0.05, 0.0), (0.1, 0.0)
    rig.loop.reference(rig.t, derivatives)  # a set-point is not followed: the plate stays level
    assert np.all(rig.run(PERIOD)[-1].reference_state == 0.0)
    rig.imu_on = False
    stale = rig.run(control_loop.MAX_COAST + 0.2)[-1]  # past the coasting: the estimator reset
    assert stale.mode == failsafe.MODE_FAILSAFE and stale.faults == failsafe.FAULT_IMU_STALE, stale.message
    np.testing.assert_array_equal(stale.voltage, NEUTRAL)


def test_the_plate_mode_needs_the_lqr():
    values = read_controller_parameters(CONFIG / "controller.yaml")
    values.update(mode="plate", law="mpc")
    with pytest.raises(ValueError, match="mode plate holds the plate with the LQR"):
        ControllerConfig.from_parameters(values)
