"""The valve's dead band and the muscles' hysteresis in the plate fit (issue 15, parts 2-3).

The linear plate fit reads a 0.1 V dead band under the 0.1 V excitation as a negative loop
gain, and 15 kPa of hysteresis as a fifth of it (docs/identification.md, Limits).
``ValveModel`` puts both into the fit's model: the lag's input through the dead band, and
the torque ``G (q - h z)`` with z the Bouc-Wen state along q.
"""

from __future__ import annotations

import functools
from dataclasses import asdict, replace
from types import SimpleNamespace

import numpy as np
import pytest
import yaml
from identification_runs import CONTROLLER, EXCITATION, IMU, NOMINAL, SPRING_OVERLAY, excited_runs
from pamplate_control.closed_loop import Delay
from pamplate_control.identification import (
    AXES,
    LINEAR,
    Estimate,
    ValveModel,
    combine,
    hysteresis_path,
    identify,
    lag_integral,
    loop_gains,
    plant_overlay,
    valve_estimates,
)
from pamplate_control.valve_compensation import ValveCompensation
from pamplate_runtime.config import from_mapping
from pamplate_sim.effects import PlantEffects, hysteresis_rate
from pamplate_sim.randomize import sample_plants
from scipy.integrate import solve_ivp

BOTH = ValveModel(dead_band=True, hysteresis=True)
#: The plant's effects: inside REALISTIC's ranges (0.1 V, 15 kPa at their tops), both at once.
DEAD_BAND, HYSTERESIS, WIDTH = 0.07, 1.0e4, 2.0e4  # [V], [Pa], [Pa] (the simulator's default width)
COMMAND_DELAY = 0.0125  # [s]


def test_the_hysteresis_integral_is_bouc_wen_along_the_lag():
    """z along the exact lag between commands, and Z = int z, against scipy's solve_ivp of the
    lag and the simulator's own Bouc-Wen rate (pamplate_sim.effects.hysteresis_rate)."""
    rng = np.random.default_rng(1)
    stamps = np.cumsum(rng.uniform(0.004, 0.006, 200))
    u = np.repeat(rng.choice([-0.3, -0.1, 0.1, 0.3], 50), 4)  # held for several commands, like the PRBS
    tau, delay, width = 0.04, 0.0123, 0.05
    terms = SimpleNamespace(hysteresis_width=width)

    def rate(s, y):
        k = np.searchsorted(stamps + delay, s, side="right") - 1
        q_rate = ((u[k] if k >= 0 else 0.0) - y[0]) / tau
        return [q_rate, hysteresis_rate(np.array([y[1]]), np.array([q_rate]), terms)[0], y[1]]

    t = np.linspace(stamps[0] + 0.02, stamps[-1], 300)
    exact = solve_ivp(rate, (stamps[0], stamps[-1] + delay), [0.0, 0.0, 0.0], dense_output=True, rtol=1e-10,
                      atol=1e-12, max_step=5e-4).sol
    acting = stamps + delay
    q, z_exact, _ = exact(acting)
    z = hysteresis_path(q, width)
    assert np.abs(z).max() > 0.9  # the loop saturates, and turns over
    assert np.allclose(z, z_exact, atol=1e-6)
    _, big_z = lag_integral(stamps, u, tau, delay, t, width)
    # Simpson's rule within the commands' intervals: 5e-5 off at worst (the trapezoid: 1.8e-3) of 0.047
    assert np.allclose(big_z, exact(t)[2], atol=2e-4)


@functools.cache
def experiment():
    """The plate alone (no ball) on the nominal plant with both effects and 12.5 ms of command
    delay, 8 s of the 0.1 V PRBS under the nominal plate loop; the linear fit and the fit with
    both effects of the same recording."""
    effects = PlantEffects(dead_band=DEAD_BAND, hysteresis=HYSTERESIS, hysteresis_width=WIDTH)
    recorded = excited_runs([NOMINAL], effects, Delay(COMMAND_DELAY), 8.0, 0, NOMINAL, ball=False,
                            imu_config=IMU)[0]
    fits = {model: identify(recorded.recording, start=1.0, gyro_cutoff=IMU.lowpass_cutoff, valve_model=model)
            for model in (LINEAR, BOTH)}
    return recorded, fits


def test_a_dead_band_and_hysteresis_are_identified_from_the_plate_alone():
    recorded, fits = experiment()
    gains = loop_gains(NOMINAL)
    linear = np.array([fits[LINEAR][n].estimates["loop_gain"].value for n in AXES]) / gains
    assert np.all(np.abs(linear - 1) > 0.2), linear  # why the effects are in the model
    for i, name in enumerate(AXES):
        e = fits[BOTH][name].estimates
        assert e["loop_gain"].value == pytest.approx(gains[i], rel=0.05), name
        assert e["valve_time_constant"].value == pytest.approx(NOMINAL.valve_time_constant, rel=0.05), name
        assert abs(e["delay"].value - COMMAND_DELAY) < 2e-3, name
        assert e["dead_band"].value == pytest.approx(DEAD_BAND, abs=0.01), name
        # h and w are in volts of q: H / K_v, W / K_v
        assert e["hysteresis"].value * NOMINAL.valve_gains[i] == pytest.approx(HYSTERESIS, rel=0.15), name
        assert e["hysteresis_width"].value * NOMINAL.valve_gains[i] == pytest.approx(WIDTH, rel=0.25), name
    overlay = plant_overlay(combine([fits[BOTH]]), NOMINAL)
    for axis in range(2):
        assert overlay.valve["dead_band"][axis].value == pytest.approx(DEAD_BAND, abs=0.01)
        assert overlay.valve["hysteresis"][axis].value == pytest.approx(HYSTERESIS, rel=0.15)
        assert overlay.valve["hysteresis_width"][axis].value == pytest.approx(WIDTH, rel=0.25)


def test_no_dead_band_or_hysteresis_is_found_where_there_is_none():
    """The model with both effects on a plant with neither: the linear fit's answer, and no
    compensation (the dead band near 0, the hysteresis not significant)."""
    recorded = excited_runs([NOMINAL], None, Delay(COMMAND_DELAY), 8.0, 0, NOMINAL, ball=False, imu_config=IMU)[0]
    result = identify(recorded.recording, start=1.0, gyro_cutoff=IMU.lowpass_cutoff, valve_model=BOTH)
    for i, name in enumerate(AXES):
        assert result[name].estimates["loop_gain"].value == pytest.approx(loop_gains(NOMINAL)[i], rel=0.02)
    overlay = plant_overlay(combine([result]), NOMINAL)
    for axis in range(2):
        assert overlay.valve["dead_band"][axis].value < 0.005
        assert overlay.valve["hysteresis"][axis].value < 0.05 * HYSTERESIS


def test_valve_yaml_takes_each_axis_s_dead_band_and_only_a_positive_invertible_hysteresis():
    def axes(dead_band, h, h_std, w):
        return {"dead_band": Estimate(dead_band, 1e-3), "hysteresis": Estimate(h, h_std),
                "hysteresis_width": Estimate(w, 1e-3)}

    def values(valve, name):
        return [e.value for e in valve[name]]

    gains = (1e5, 2e5)  # [Pa/V] each axis's valve: h and w in volts of q, times its own gain
    valve = valve_estimates({"x": axes(0.02, 0.10, 1e-3, 0.15), "y": axes(0.08, 0.05, 1e-3, 0.15)}, gains)
    assert values(valve, "dead_band") == [0.02, 0.08]
    assert values(valve, "hysteresis") == pytest.approx([1e4, 1e4])
    assert values(valve, "hysteresis_width") == pytest.approx([1.5e4, 3e4])
    # x not positive, y not below its width (no inverse): neither compensated
    valve = valve_estimates({"x": axes(0.0, -0.002, 2e-3, 0.15), "y": axes(0.0, 0.2, 1e-3, 0.15)}, gains)
    assert values(valve, "hysteresis") == [0.0, 0.0]
    # positive by less than 2 std: compensated all the same (too little costs more than too much)
    valve = valve_estimates({"x": axes(0.0, 0.002, 2e-3, 0.15), "y": axes(0.0, 0.002, 1e-3, 0.15)}, gains)
    assert values(valve, "hysteresis") == pytest.approx([200.0, 400.0])
    assert valve_estimates({n: {} for n in AXES}, gains) == {}  # the linear model: nothing to say


def test_the_identify_tool_writes_the_valve_compensation(tmp_path):
    from identification_runs import write_bag
    from pamplate_bringup.identify import main

    recorded, fits = experiment()
    bag = write_bag(recorded, tmp_path / "bag")
    out = tmp_path / "identified"
    assert main([str(bag), "--out", str(out), "--gyro-cutoff", str(IMU.lowpass_cutoff),
                 "--dead-band", "--hysteresis"]) == 0
    written = yaml.safe_load((out / "controller.yaml").read_text())["/**/controller"]["ros__parameters"]
    expected = plant_overlay(combine([fits[BOTH]]), NOMINAL).valve
    for name in ("dead_band", "hysteresis", "hysteresis_width"):
        # the bag's round trip (stamps to the nanosecond) moves the fit a little: within 2 std
        for value, e in zip(written["valve"][name], expected[name], strict=True):
            assert value == pytest.approx(e.value, abs=2 * e.std), (name, value, e)
    # what the controller reads back over its own valve.*: the identified compensation, per axis
    read = from_mapping(ValveCompensation, "valve", asdict(CONTROLLER.valve) | written["valve"])
    assert asdict(read) == asdict(CONTROLLER.valve) | {k: tuple(v) for k, v in written["valve"].items()}
    assert "valve.dead_band" in (out / "identification.md").read_text()


def test_a_multi_level_excitation_tells_the_dead_band_from_the_gain():
    """Under a binary PRBS the valve opens by one amplitude less its dead band, so the fit trades
    the dead band against the loop gain, and noise picks the point on that line (over the
    robustness benchmark's 200 plants the two errors correlate at 0.77). A sequence of four
    amplitudes opens it by four: the pair is determined. Plant 126 of the benchmark's draw (every
    effect; x's dead band 0.020 V, y's 0.063 V), the plate held by the loop designed on
    config/muscle_spring.yaml, 12 s, three noise seeds: the 0.2 V binary PRBS gave x 1.439 of the
    true loop gain with a 0.077 V dead band on seed 0, 4 levels of up to 0.3 V 0.91-0.99 of it
    and the dead bands within 13 mV (docs/identification.md)."""
    design = replace(NOMINAL, **SPRING_OVERLAY)
    plant = sample_plants(NOMINAL, 200, 15).take([126])
    binary, levels = replace(EXCITATION, amplitude=0.2), replace(EXCITATION, amplitude=0.3, levels=4)

    def fit(excitation, seed):
        recorded = excited_runs(plant.params, plant.effects, Delay(plant.command_delay, plant.command_jitter), 12.0,
                                seed, design, excitation, ball=False, imu_config=IMU)[0]
        axes = identify(recorded.recording, start=1.0, gyro_cutoff=IMU.lowpass_cutoff, valve_model=BOTH,
                        gyro_range=IMU.gyro_full_scale)
        gains = np.array([axes[n].estimates["loop_gain"].value for n in AXES]) / loop_gains(plant.params[0])
        return gains, np.array([axes[n].estimates["dead_band"].value for n in AXES]) - plant.effects.dead_band[:, 0]

    gains, dead_band = fit(binary, 0)
    assert np.abs(gains - 1).max() > 0.2 and np.abs(dead_band).max() > 0.03  # why the levels
    for seed in range(3):
        gains, dead_band = fit(levels, seed)
        assert np.all(np.abs(gains - 1) < 0.12), (seed, gains)
        assert np.all(np.abs(dead_band) < 0.015), (seed, dead_band)
