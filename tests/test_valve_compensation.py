"""The loop's compensation of the valves' dead band and the muscles' hysteresis (no ROS)."""

from dataclasses import replace
from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from pamplate_control.valve_compensation import (
    NO_COMPENSATION,
    HysteresisCompensator,
    bouc_wen_step,
)
from pamplate_sim.effects import hysteresis_rate, valve_opening
from pamplate_sim.plant import load_plant_params
from ros_processes import CONFIG
from scipy.integrate import solve_ivp

PARAMS = load_plant_params(CONFIG / "plant.yaml")
KV = np.array([PARAMS.valve_gain_x, 1.3 * PARAMS.valve_gain_y])  # [Pa/V] two unlike valves: each axis its own
HYSTERESIS, WIDTH = 1.5e4, 2.0e4  # [Pa] the top of REALISTIC's range, the simulator's default width
PERIOD = 0.005  # [s]
HYSTERETIC = replace(NO_COMPENSATION, hysteresis=(HYSTERESIS,) * 2, hysteresis_width=(WIDTH,) * 2)


def simulated_hysteresis(z0: float, dp_path) -> float:
    """z at the end of the piecewise-linear path ``dp_path`` under the simulator's Bouc-Wen rate."""
    terms = SimpleNamespace(hysteresis_width=WIDTH)
    z = np.array([z0])
    for start, end in zip(dp_path[:-1], dp_path[1:], strict=False):
        rate = np.array([end - start])  # dp per unit of a time of 1

        def f(_, y, rate=rate):
            return hysteresis_rate(y, rate, terms)

        z = solve_ivp(f, (0.0, 1.0), z, rtol=1e-10, atol=1e-12).y[:, -1]
    return float(z[0])


@given(z0=st.floats(-1.0, 1.0), travels=st.lists(st.floats(-6e4, 6e4), min_size=1, max_size=4))
def test_the_exact_step_is_the_simulator_s_hysteresis_integrated(z0, travels):
    path = np.concatenate([[0.0], np.cumsum(travels)])
    z = np.array([z0])
    for travel in travels:
        z = bouc_wen_step(z, np.array([travel]), WIDTH)
    assert z[0] == pytest.approx(simulated_hysteresis(z0, path), abs=1e-7)


def effective_pressure_error(opening) -> float:
    """Worst |dp - H z - design dp| [Pa] over 2 s of a wandering command on a plant with the
    hysteresis, both axes, the valves opened to ``opening(compensator, t, u)``; the design dp is
    the lag of K_v u the law's model assumes."""
    kv, tau = KV, PARAMS.valve_time_constant
    compensator = HysteresisCompensator(HYSTERETIC, kv, tau)
    terms = SimpleNamespace(hysteresis_width=WIDTH)
    rng = np.random.default_rng(0)
    plant, design, worst = np.zeros(4), np.zeros(2), 0.0
    for k in range(400):
        t = k * PERIOD
        u = 0.3 * np.sin(2 * np.pi * np.array([1.3, 2.1]) * t) + 0.05 * rng.standard_normal(2)
        sent = opening(compensator, t, u)
        compensator.sent(t, sent)

        def f(_, y, sent=sent):
            dp_rate = (kv * sent - y[:2]) / tau
            return np.concatenate([dp_rate, hysteresis_rate(y[2:], dp_rate, terms)])

        plant = solve_ivp(f, (0.0, PERIOD), plant, rtol=1e-9, atol=1e-6).y[:, -1]
        design = kv * u + (design - kv * u) * np.exp(-PERIOD / tau)
        worst = max(worst, float(np.abs(plant[:2] - HYSTERESIS * plant[2:] - design).max()))
    return worst


def test_the_compensated_muscles_act_as_the_design_model_s():
    exact = effective_pressure_error(lambda c, t, u: c.opening(t, u))

    def static(compensator, t, u):  # H z / K_v added: the valve's lag delays it behind z
        compensator.advance(t)
        return u + HYSTERESIS * compensator.z / KV

    assert exact < 0.15 * HYSTERESIS, exact  # measured 1060 Pa (the held command within a period)
    assert effective_pressure_error(static) > 0.5 * HYSTERESIS  # measured 12200 Pa
    assert effective_pressure_error(lambda c, t, u: u) > 0.5 * HYSTERESIS  # H z itself


def test_a_settled_pressure_is_held_and_a_saturated_hysteresis_is_offset():
    compensator = HysteresisCompensator(HYSTERETIC, KV, PARAMS.valve_time_constant)
    compensator.sent(0.0, np.array([0.5, -0.5]))
    compensator.advance(2.0)  # 40 time constants: dp at K_v u, z 1 - exp(-K_v u / W) its way
    dp, z = compensator.dp.copy(), compensator.z.copy()
    np.testing.assert_allclose(dp, KV * np.array([0.5, -0.5]), rtol=1e-9)
    np.testing.assert_allclose(z, np.array([1, -1]) * (1 - np.exp(-KV * 0.5 / WIDTH)), rtol=1e-9)
    # asked for the effective pressure it has: dp held
    np.testing.assert_allclose(compensator.opening(2.0, (dp - HYSTERESIS * z) / KV), [0.5, -0.5])
    # z saturated and dp moving its way: z stays, H z / K_v is all there is to add
    compensator.z = np.array([1.0, -1.0])
    u = np.array([0.7, -0.7])
    np.testing.assert_allclose(compensator.opening(2.0, u), u + HYSTERESIS * compensator.z / KV)


def test_a_hysteresis_without_an_inverse_is_refused():
    with pytest.raises(ValueError, match=r"valve.hysteresis \[0.0, 20000.0\] must be below valve.hysteresis_width"):
        replace(NO_COMPENSATION, hysteresis=(0.0, 2e4), hysteresis_width=(1e4, 2e4))
    with pytest.raises(ValueError, match="hysteresis_width must be positive"):
        replace(NO_COMPENSATION, hysteresis_width=(0.0, 2e4))


def test_dead_band_compensation_inverts_the_dead_band_outside_its_smoothing():
    valve = replace(NO_COMPENSATION, dead_band=(0.1, 0.1), dead_band_smoothing=0.02)
    u = np.repeat([[-0.5], [-0.02], [-0.01], [0.0], [0.01], [0.3]], 2, axis=1)  # commands (x, y)
    sent = valve.voltage(u)
    np.testing.assert_allclose(sent[:, 0], [-0.6, -0.12, -0.06, 0.0, 0.06, 0.4])
    np.testing.assert_array_equal(sent[:, 0], sent[:, 1])
    # what a valve with that dead band opens: the command, outside the ramp
    opening = valve_opening(sent, 0.1)
    np.testing.assert_allclose(opening[[0, 1, 5]], u[[0, 1, 5]])
    np.testing.assert_array_equal(NO_COMPENSATION.voltage(u), u)
    with pytest.raises(ValueError, match="dead_band_smoothing"):
        replace(NO_COMPENSATION, dead_band=(0.0, 0.1))


def test_each_axis_has_its_own_dead_band_and_hysteresis():
    valve = replace(NO_COMPENSATION, dead_band=(0.1, 0.0), dead_band_smoothing=0.02)
    np.testing.assert_allclose(valve.voltage(np.array([0.3, 0.3])), [0.4, 0.3])
    compensator = HysteresisCompensator(replace(NO_COMPENSATION, hysteresis=(HYSTERESIS, 0.0),
                                                hysteresis_width=(WIDTH,) * 2),
                                        KV, PARAMS.valve_time_constant)
    compensator.advance(0.0)
    compensator.z = np.array([1.0, 1.0])
    u = np.array([0.7, 0.7])
    # x: H z / K_v added (z saturated, dp moving its way); y: no hysteresis, the law's u as it is
    np.testing.assert_allclose(compensator.opening(0.0, u), [0.7 + HYSTERESIS / KV[0], 0.7])


