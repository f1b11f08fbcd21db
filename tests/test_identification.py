"""Identification from recorded experiments (issue 15, part 2), on the batch simulator.

The plants are randomised (pamplate_sim.randomize: every plant.yaml parameter within
+-20 %, a level offset within +-1 deg, 5-20 ms of command delay; a gyro bias within
+-0.3 deg/s), the controller runs on the nominal design with a guessed 10 ms delay and
its PRBS excitation (0.1 V, 20 ms bits), and the identification gets only what a bag
holds: commands, IMU and touchscreen readings with their stamps.

Tolerances (docs/identification.md has what was measured): loop gain and valve time
constant 5 %, delay 2 ms, gyro bias 3e-4 rad/s, level offset 0.5 mrad, rolling gain 5 % (7 s of data).

The plate-only experiment (``ball=False``: the plants without a ball, the controller in
``mode: plate``) has the same loop gain to find: the linear model's theta_ddot per pascal
is K / J_p with or without the ball (its inertia and its coupling cancel, m_e J_p / m_e).
"""

from __future__ import annotations

import functools
import math
from dataclasses import replace

import numpy as np
import pytest
import yaml
from identification_runs import (
    CONTROLLER,
    EXCITATION,
    IMU,
    NOMINAL,
    SPRING_OVERLAY,
    controller,
    excited_run,
    excited_runs,
    random_plant,
    settle_and_rms,
)
from pamplate_control.closed_loop import Delay
from pamplate_control.config import design
from pamplate_control.excitation import ExcitationConfig, ExcitedLaw, prbs
from pamplate_control.failsafe import MODE_ACTIVE
from pamplate_control.identification import (
    AXES,
    Estimate,
    Recording,
    combine,
    identify,
    lag_integral,
    loop_gains,
    plant_overlay,
    tilt_gains,
    weighted_mean,
)
from pamplate_control.law import LawInput, LqrLaw

#: Seeds of plants whose experiment stays in the linear range (|theta| < 0.1 rad).
SEEDS = (1, 3)
DURATION = 8.0  # [s] of which the fits use from 1 s on
TOLERANCE = {"loop_gain": 0.05, "valve_time_constant": 0.05, "rolling_gain": 0.05}
ROLLING_GAIN = 5 / 7 * NOMINAL.gravity


@functools.cache
def experiment(seed: int, ball: bool = True):
    """(true plant, its recorded excited run, the identification) of plant ``seed`` (with
    ``ball``, or the plate alone); each run is paid by the first test that needs it (each
    within pytest's timeout)."""
    plant = random_plant(seed)
    recorded = excited_run(plant, DURATION, seed=seed, ball=ball)
    return plant, recorded, identify(recorded.recording, start=1.0, gyro_cutoff=IMU.lowpass_cutoff)


def test_prbs_is_a_binary_sequence_of_the_amplitude_from_its_start():
    config = ExcitationConfig(amplitude=0.2, bit_period=0.02, start=0.5, levels=1)
    t = np.arange(0, 20.0, 0.005)
    u = prbs(config, t)
    assert np.all(u[t < 0.5] == 0.0)
    assert set(np.unique(u[t >= 0.5])) == {-0.2, 0.2}
    assert np.all(u[(t >= 0.5) & (t < 0.52)] == u[t >= 0.5][0])  # held for one bit
    x, y = u[t >= 0.5].T
    assert abs(np.corrcoef(x, y)[0, 1]) < 0.1  # the axes are uncorrelated
    assert abs(x.mean()) < 0.01


def test_a_multi_level_sequence_steps_the_amplitude_and_keeps_the_binary_signs():
    """levels > 1: each bit at one of amplitude k / levels, each level about as often, the signs
    the binary sequence's; the levels of the two axes and of successive bits uncorrelated."""
    binary = ExcitationConfig(amplitude=0.3, bit_period=0.02, start=0.0, levels=1)
    t = np.arange(0, 1023 * 0.02, 0.02)  # one bit each, the whole sequence
    u, signs = prbs(replace(binary, levels=4), t), prbs(binary, t)
    assert np.allclose(np.unique(np.abs(u)), [0.075, 0.15, 0.225, 0.3])
    assert np.all(np.sign(u) == np.sign(signs))
    counts = np.unique(np.abs(u[:, 0]).round(4), return_counts=True)[1]
    assert counts.min() > 0.8 * len(t) / 4
    level_x, level_y = np.abs(u).T
    assert abs(np.corrcoef(level_x, level_y)[0, 1]) < 0.1
    assert abs(np.corrcoef(level_x[1:], level_x[:-1])[0, 1]) < 0.1
    with pytest.raises(ValueError, match="excitation.levels must be at least 1"):
        replace(binary, levels=0)


def test_the_excited_law_adds_the_sequence_and_restarts_with_the_law():
    law = LqrLaw(design(NOMINAL, CONTROLLER))
    config = ExcitationConfig(amplitude=0.3, bit_period=0.01, start=0.0, levels=1)
    excited = ExcitedLaw(law, config, 0.005)
    z = np.zeros(10)
    law_input = LawInput(z, z, np.zeros(2), np.zeros(2), None)
    first = [excited.command(law_input).u for _ in range(6)]
    assert np.allclose(first, prbs(config, np.arange(6) * 0.005))
    excited.reset()
    assert np.allclose(excited.command(law_input).u, first[0])
    assert excited.name == "lqr" and excited.design is law.design


def test_a_recording_too_short_or_without_commands_is_refused():
    from pamplate_bringup.experiment_data import ExperimentData
    from pamplate_bringup.identify import recording

    with pytest.raises(ValueError, match="no valve and no imu series"):
        recording(ExperimentData(t0=0, series={}, receive_times={}, reference_names=[]))
    short = Recording(np.arange(50) * 0.005, np.full((50, 2), 5.0), np.arange(50) * 0.005, np.zeros((50, 3)),
                      np.tile([0.0, 0.0, 9.81], (50, 1)))
    with pytest.raises(ValueError, match="too few samples"):
        identify(short)


def test_an_axis_whose_loop_gain_is_not_positive_gives_no_overlay():
    # A 0.1 V valve dead band under the 0.1 V excitation gave -33 and -14 rad/s^2/V
    # (docs/identification.md, Limits): a design on that would have its gain's sign wrong.
    estimates = {name: {"loop_gain": Estimate(gain, 5.0), "valve_time_constant": Estimate(0.05, 1e-3),
                        "delay": Estimate(0.01, 1e-3), "tilt_gain": Estimate(0.0, 1.0)}
                 for name, gain in (("x", 230.0), ("y", -14.0))}
    with pytest.raises(ValueError, match="axis y: the identified loop gain -14 rad/s\\^2/V is not positive"):
        plant_overlay(estimates, NOMINAL)
    estimates["y"]["loop_gain"] = Estimate(math.nan, 5.0)
    with pytest.raises(ValueError, match="axis y: the identified loop gain nan"):
        plant_overlay(estimates, NOMINAL)
    estimates["y"]["loop_gain"] = Estimate(357.0, 5.0)
    np.testing.assert_allclose(loop_gains(plant_overlay(estimates, NOMINAL).params), [230.0, 357.0], rtol=1e-9)


def test_the_overlay_has_each_axis_its_own_valve_gain():
    """Each valve's gain from its own axis's loop gain: the design then has the loop gain each
    axis was measured with. (One gain for both, their geometric mean, gave designs 0.68-1.50 of
    the plants' loop gains where the beams' inertias were off by unlike amounts: docs/control.md.)"""
    ratios, stds = np.array([1.3, 0.8]), np.array([1.0, 20.0])  # identified / nominal; [rad/s^2/V]
    estimates = {
        name: {
            "loop_gain": Estimate(loop_gains(NOMINAL)[i] * ratios[i], stds[i]),
            "valve_time_constant": Estimate(NOMINAL.valve_time_constant, 1e-3),
            "delay": Estimate(0.01, 1e-3),
            "tilt_gain": Estimate(tilt_gains(NOMINAL)[i], 1.0),
        }
        for i, name in enumerate(AXES)
    }
    overlay = plant_overlay(estimates, NOMINAL)
    np.testing.assert_allclose(loop_gains(overlay.params), loop_gains(NOMINAL) * ratios, rtol=1e-9)
    np.testing.assert_allclose(overlay.params.valve_gains, np.array(NOMINAL.valve_gains) * ratios, rtol=1e-9)
    assert overlay.params.valve_gains == tuple(k.value for k in overlay.valve_gains)
    # each gain as precise as its own axis's loop gain
    np.testing.assert_allclose([k.std / k.value for k in overlay.valve_gains], stds / (loop_gains(NOMINAL) * ratios),
                               rtol=1e-9)


def test_the_lag_integral_is_the_exact_solution():
    """Q = int q with tau q' + q = u(t - d) held from each stamp, against scipy's solve_ivp."""
    from scipy.integrate import solve_ivp

    rng = np.random.default_rng(0)
    stamps = np.cumsum(rng.uniform(0.004, 0.006, 60))
    u = rng.normal(size=60)
    tau, delay = 0.04, 0.0123
    t = np.linspace(stamps[0] + 0.02, stamps[-1], 100)

    def rate(s, z):
        k = np.searchsorted(stamps + delay, s, side="right") - 1
        return [((u[k] if k >= 0 else 0.0) - z[0]) / tau, z[0]]

    exact = solve_ivp(rate, (stamps[0], t[-1]), [0.0, 0.0], t_eval=t, rtol=1e-10, atol=1e-12, max_step=1e-3)
    assert np.allclose(lag_integral(stamps, u, tau, delay, t), exact.y[1], atol=1e-7)


@pytest.mark.parametrize("ball", [True, False], ids=["ball", "plate"])
@pytest.mark.parametrize("seed", SEEDS)
def test_randomised_plants_are_recovered_within_the_tolerances(seed, ball):
    plant, recorded, result = experiment(seed, ball)
    assert not recorded.run.left_plate.any()
    assert np.all(recorded.run.modes[recorded.run.t > 0.5] == MODE_ACTIVE)  # no touch needed without a ball
    gains = loop_gains(plant.params)
    for i, (name, axis) in enumerate(result.items()):
        e = axis.estimates
        assert not axis.warnings
        assert e["loop_gain"].value == pytest.approx(gains[i], rel=TOLERANCE["loop_gain"]), name
        assert e["valve_time_constant"].value == pytest.approx(plant.params.valve_time_constant,
                                                               rel=TOLERANCE["valve_time_constant"]), name
        assert abs(e["delay"].value - plant.command_delay) < 2e-3, name
        bias = plant.gyro_bias[1 if name == "x" else 0]
        assert abs(e["gyro_bias"].value - bias) < 3e-4, name
        if not ball:  # nothing on the touchscreen: the ball's terms are left out of the fit
            assert axis.ball_fit is None and "rolling_gain" not in e and "ball_weight" not in e
            continue
        assert abs(e["level_offset"].value - plant.level_offset[i]) < 5e-4, name
        assert e["rolling_gain"].value == pytest.approx(ROLLING_GAIN, rel=TOLERANCE["rolling_gain"]), name


#: [N m/rad] the shipped spring overlay's muscle stiffness (the Tondu-Lopez pair at mid-range).
SPRING = SPRING_OVERLAY["muscle_stiffness_x"]


def true_tilt_gains(params, ball: bool) -> np.ndarray:
    """(x, y) d theta_ddot / d theta of the plant: the linear model's, or -k_theta / J without a ball."""
    if ball:
        return tilt_gains(params)
    return -np.array(params.springs) / np.array([params.plate_inertia_x, params.plate_inertia_y])


def test_the_overlay_has_each_axis_its_own_spring():
    """Each axis has its own pair of muscles, at its own pressure and length: two springs, each
    from its own axis's tilt gain, however much better the other axis was measured (one spring
    for both, the inverse-variance mean, made designs 33-41 % soft on plants whose axes differ
    2:1; the plain mean overshot: docs/control.md)."""
    springs, stds = (90.0, 45.0), (0.5, 50.0)  # [N m/rad], [1/s^2]: x measured 100 times finer
    estimates = {
        name: {
            "loop_gain": Estimate(loop_gains(NOMINAL)[i], 1.0),
            "valve_time_constant": Estimate(NOMINAL.valve_time_constant, 1e-3),
            "delay": Estimate(0.01, 1e-3),
            "tilt_gain": Estimate(tilt_gains(NOMINAL.with_springs(springs[i]))[i], stds[i]),
        }
        for i, name in enumerate(AXES)
    }
    overlay = plant_overlay(estimates, NOMINAL)
    np.testing.assert_allclose([k.value for k in overlay.muscle_stiffness], springs, rtol=1e-6)
    assert overlay.params.springs == tuple(k.value for k in overlay.muscle_stiffness)


@pytest.mark.parametrize("ball", [True, False], ids=["ball", "plate"])
def test_the_muscles_stiffness_is_recovered_and_its_absence_too(ball):
    """The spring (-1120 / -2808 1/s^2 on plant 1: a 5-8 Hz plate) within 10 % (measured 1-5 %),
    and so the overlay's muscle stiffness; the randomised plants have none, and the fit must
    say so (within 5 % of the spring's). The controller is designed with the spring overlay:
    the springless design lost the plate (1 rad) and the ball on this plant."""
    plant = random_plant(SEEDS[0])
    plant = replace(plant, params=plant.params.with_springs(SPRING))
    recorded = excited_run(plant, DURATION, seed=SEEDS[0], ball=ball, design=NOMINAL.with_springs(SPRING))
    result = identify(recorded.recording, start=1.0, gyro_cutoff=IMU.lowpass_cutoff)
    springless = experiment(SEEDS[0], ball)
    for i, name in enumerate(AXES):
        assert not result[name].warnings, name
        spring = true_tilt_gains(plant.params, ball)[i]
        assert result[name].estimates["tilt_gain"].value == pytest.approx(spring, rel=0.10), name
        none = true_tilt_gains(springless[0].params, ball)[i]
        assert abs(springless[2][name].estimates["tilt_gain"].value - none) < 0.05 * abs(spring), name
    estimates = {name: axis.estimates for name, axis in result.items()}
    for k in plant_overlay(estimates, plant.params).muscle_stiffness:
        assert k.value == pytest.approx(SPRING, rel=0.10)
    assert max(plant_overlay({n: a.estimates for n, a in springless[2].items()}, NOMINAL).params.springs) < \
        0.05 * SPRING


def test_an_experiment_beyond_the_linear_range_is_flagged():
    """Plant 2 (loop gain +75 % on x, 18 ms delay) under the nominal controller with a 10 ms guess
    and three times the excitation swings the plate past 0.1 rad: the identification says so
    instead of passing it off. (The 0.1 V experiment stayed within 0.076 rad once the gains
    were designed for robustness to delay and gain error, bryson.voltage 0.2 V.)"""
    plant = random_plant(2)
    recorded = excited_run(plant, 5.0, seed=2, excitation=replace(EXCITATION, amplitude=0.3))
    result = identify(recorded.recording, start=1.0, gyro_cutoff=IMU.lowpass_cutoff)
    assert np.abs(recorded.run.states[:, 0, 4]).max() > 0.1
    assert any("linear range" in w for w in result["x"].warnings)


def test_an_experiment_that_clips_the_gyro_is_flagged():
    """The plate-only experiment read by a gyro of 1.5 rad/s full scale (the MPU6050's is 4.37): the
    y axis's rate (2.0 rad/s at its peak) clips on a few per cent of the samples, the x axis's
    (0.7 rad/s) never. The identification says so on y alone, and only when told the range. (On
    the benchmark's plant 177 at the 0.2 V PRBS, 4 % clipped samples put the delay at 42 ms for
    a true 16 ms.)"""
    plant = random_plant(SEEDS[0])
    imu = replace(plant.imu, gyro_lsb_per_dps=IMU.gyro_lsb_per_dps * IMU.gyro_full_scale / 1.5)
    recorded = excited_runs([plant.params], plant.effects, Delay(plant.command_delay), DURATION, SEEDS[0],
                            ball=False, imu_config=imu)[0]
    clipped = np.abs(recorded.recording.gyro) >= imu.gyro_full_scale
    assert clipped[:, 0].any() and not clipped[:, 1].any()  # angular_velocity.x is the y axis's
    result = identify(recorded.recording, start=1.0, gyro_cutoff=IMU.lowpass_cutoff, gyro_range=imu.gyro_full_scale)
    assert result["y"].gyro_clipped > 0 and result["y"].excitation_too_large
    assert any("full scale" in w for w in result["y"].warnings)
    assert result["x"].gyro_clipped == 0 and not result["x"].excitation_too_large and not result["x"].warnings
    blind = identify(recorded.recording, start=1.0, gyro_cutoff=IMU.lowpass_cutoff)
    assert not blind["y"].warnings and not blind["y"].excitation_too_large


def test_a_bag_that_lost_commands_is_flagged():
    """Every 20th command missing (a recorder that dropped messages): the input between the
    others is not known, and the identification says so."""
    _, recorded, result = experiment(SEEDS[0])
    assert not any("gaps" in w for w in result["x"].warnings)
    rec = recorded.recording
    keep = np.arange(len(rec.valve_t)) % 20 != 0
    lossy = replace(rec, valve_t=rec.valve_t[keep], valve=rec.valve[keep])
    assert any("gaps" in w for w in identify(lossy, start=1.0, gyro_cutoff=IMU.lowpass_cutoff)["x"].warnings)


@pytest.mark.parametrize("seed", SEEDS[:2])
def test_the_controller_designed_on_the_identified_plant_performs_like_the_true_ones(seed):
    plant, _, result = experiment(seed)
    overlay = plant_overlay(combine([result]), NOMINAL)
    no_excitation = replace(EXCITATION, amplitude=0.0)
    true_design = settle_and_rms(plant.params, controller(no_excitation, plant.command_delay), plant)
    identified = settle_and_rms(overlay.params, controller(no_excitation, overlay.command_delay.value), plant)
    assert not true_design[0] and not identified[0]
    assert identified[1] == pytest.approx(true_design[1], abs=0.15), (identified, true_design)
    assert identified[2] == pytest.approx(true_design[2], rel=0.1), (identified, true_design)


def test_the_identify_tool_reads_a_bag_and_writes_the_overlays(tmp_path):
    from identification_runs import write_bag
    from pamplate_bringup.identify import main

    plant, recorded, direct = experiment(SEEDS[0])
    bag = write_bag(recorded, tmp_path / "bag")
    out = tmp_path / "identified"
    assert main([str(bag), "--out", str(out), "--gyro-cutoff", str(IMU.lowpass_cutoff)]) == 0
    overlay = yaml.safe_load((out / "plant.yaml").read_text())["/**"]["ros__parameters"]["plant"]
    expected = plant_overlay(combine([direct]), NOMINAL)
    # the bag's samples are the run's (its stamps in ns): the same answer to the fit's precision
    for name in ("valve_gain_x", "valve_gain_y"):
        assert overlay[name] == pytest.approx(getattr(expected.params, name), rel=2e-3)
    assert overlay["valve_time_constant"] == pytest.approx(expected.params.valve_time_constant, rel=5e-3)
    delay = yaml.safe_load((out / "controller.yaml").read_text())["/**/controller"]["ros__parameters"]
    assert delay["delay"]["command"] == pytest.approx(plant.command_delay, abs=2e-3)
    identified = yaml.safe_load((out / "identified.yaml").read_text())
    assert identified["x"]["rolling_gain"]["value"] == pytest.approx(ROLLING_GAIN, rel=TOLERANCE["rolling_gain"])
    assert math.isfinite(identified["y"]["level_offset"]["std"])
    assert (out / "fit-0-x.png").stat().st_size > 10_000
    report = (out / "identification.md").read_text()
    assert "![](fit-0-y.png)" in report
    assert "full scale" not in report  # the installed simulator.yaml's range: 4.37 rad/s, not reached
    peak = np.abs(recorded.recording.gyro[:, 0]).max()  # the y axis's rate
    assert main([str(bag), "--out", str(tmp_path / "clipped"), "--gyro-cutoff", str(IMU.lowpass_cutoff),
                 "--gyro-range", str(peak)]) == 0
    assert "axis y: the gyro read its full scale" in (tmp_path / "clipped" / "identification.md").read_text()


def test_the_identify_tool_combines_a_plate_bag_with_a_ball_bag(tmp_path):
    """The plate's quantities from both bags (inverse-variance means), the ball's from the ball bag."""
    from identification_runs import write_bag
    from pamplate_bringup.identify import main

    plant, ball_run, ball = experiment(SEEDS[0])
    _, plate_run, plate = experiment(SEEDS[0], False)
    bags = [write_bag(run, tmp_path / name) for name, run in (("plate", plate_run), ("ball", ball_run))]
    out = tmp_path / "identified"
    assert main([*map(str, bags), "--out", str(out), "--gyro-cutoff", str(IMU.lowpass_cutoff)]) == 0
    identified = yaml.safe_load((out / "identified.yaml").read_text())
    for i, name in enumerate(("x", "y")):
        both = identified[name]
        alone = [result[name].estimates["loop_gain"] for result in (plate, ball)]
        assert both["loop_gain"]["value"] == pytest.approx(weighted_mean(alone).value, rel=2e-3)
        assert both["loop_gain"]["value"] == pytest.approx(loop_gains(plant.params)[i], rel=TOLERANCE["loop_gain"])
        assert both["loop_gain"]["std"] < min(e.std for e in alone)
        assert "rolling_gain" not in plate[name].estimates  # the ball bag's
        assert both["rolling_gain"]["value"] == pytest.approx(ROLLING_GAIN, rel=TOLERANCE["rolling_gain"])
    overlay = yaml.safe_load((out / "plant.yaml").read_text())["/**"]["ros__parameters"]["plant"]
    assert overlay["valve_time_constant"] == pytest.approx(plant.params.valve_time_constant,
                                                           rel=TOLERANCE["valve_time_constant"])
    report = (out / "identification.md").read_text()
    assert "![](fit-0-x.png)" in report and "![](fit-1-y.png)" in report
