"""The vectorized batch simulator: accuracy of its RK4, events, per-plant parameters."""

from dataclasses import replace

import control
import numpy as np
import pytest
from pamplate_sim.batch import BatchPlant, run_closed_loop
from pamplate_sim.plant import STATE_SIZE, derivatives, linear_model, load_plant_params
from ros_processes import CONFIG
from scipy.integrate import solve_ivp


@pytest.fixture(scope="module")
def params():
    return load_plant_params(CONFIG / "plant.yaml")


def test_fixed_step_rk4_matches_solve_ivp_at_tight_tolerance(params):
    # Open loop, valve command switching once, 0.4 s: the plate turns by up to 1.1 rad
    # (strongly nonlinear), the ball stays on the plate.
    x0 = np.array([0.03, -0.05, -0.02, 0.04, 0.01, -0.05, -0.01, 0.05, 2e3, -1e3])
    commands = [np.array([4.95, 5.08]), np.array([5.06, 4.93])]
    plant = BatchPlant(params, x0[None], dt=1e-3)
    reference = x0
    for u in commands:
        plant.advance(u[None], 0.2)
        exact = solve_ivp(lambda t, s, u=u: derivatives(s, u, params), (0, 0.2), reference, method="DOP853",
                          rtol=1e-10, atol=1e-13)
        reference = exact.y[:, -1]
    assert not plant.left_plate[0]
    assert plant.t == pytest.approx(0.4)
    assert np.max(np.abs(plant.state[0, [4, 6]])) > 1.0
    scale = np.array([1, 1, 1, 1, 1, 1, 1, 1, 1e5, 1e5])  # dp in bar-sized units
    error = np.abs(plant.state[0] - reference) / scale
    assert np.max(error) < 1e-8, error  # RK4 at 1 ms: ~1e-10 here


def test_per_plant_parameters_match_single_runs(params):
    variants = [params, replace(params, ball_mass=0.03), replace(params, plate_mass=3.5, valve_time_constant=0.08)]
    x0 = np.tile([0.02, 0.0, -0.01, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0], (3, 1))
    u = np.array([[5.2, 4.9], [5.2, 4.9], [4.7, 5.4]])
    together = BatchPlant(variants, x0)
    together.advance(u, 0.25)
    for k, p in enumerate(variants):
        alone = BatchPlant(p, x0[k : k + 1])
        alone.advance(u[k : k + 1], 0.25)
        np.testing.assert_allclose(together.state[k], alone.state[0], rtol=1e-12, atol=1e-15)
    assert not np.allclose(together.state[0], together.state[1])


def test_leaving_the_plate_is_a_latched_event_with_its_time(params):
    x0 = np.zeros((2, STATE_SIZE))
    x0[0, 1] = 1.0  # rolling at 1 m/s towards +x
    plant = BatchPlant(params, x0)
    u = np.full((2, 2), params.valve_neutral_voltage)

    def edge(t, s):
        return abs(s[0]) - params.plate_width / 2

    edge.terminal = True
    exact = solve_ivp(lambda t, s: derivatives(s, u[0], params), (0, 1), x0[0], events=edge, rtol=1e-10, atol=1e-13)
    plant.advance(u, 0.5)
    assert plant.left_plate.tolist() == [True, False]
    assert plant.left_at[0] == pytest.approx(exact.t_events[0][0], abs=1e-4)
    assert np.isnan(plant.left_at[1])
    frozen = plant.state[0].copy()
    plant.advance(u, 0.5)
    assert np.array_equal(plant.state[0], frozen) and np.all(np.isfinite(plant.state))
    assert abs(frozen[0]) == pytest.approx(params.plate_width / 2, abs=2e-3)  # frozen at the edge
    plant.set_state(np.zeros(STATE_SIZE), which=0)
    assert not plant.left_plate[0] and np.isnan(plant.left_at[0])


def test_start_off_the_plate_is_latched_at_once(params):
    x0 = np.zeros((1, STATE_SIZE))
    x0[0, 2] = params.plate_length
    plant = BatchPlant(params, x0)
    assert plant.left_plate[0] and plant.left_at[0] == 0.0


def test_bad_inputs_are_refused(params):
    plant = BatchPlant(params, np.zeros((2, STATE_SIZE)))
    with pytest.raises(ValueError, match="finite"):
        plant.advance(np.array([[5.0, np.nan], [5.0, 5.0]]), 0.01)
    with pytest.raises(ValueError, match="shape"):
        plant.advance(np.full((3, 2), 5.0), 0.01)
    with pytest.raises(ValueError, match="dt"):
        BatchPlant(params, np.zeros((1, STATE_SIZE)), dt=6e-3)
    with pytest.raises(ValueError, match="parameter sets"):
        BatchPlant([params], np.zeros((2, STATE_SIZE)))


def test_state_derivative_is_the_plant_model(params):
    x0 = np.array([[0.05, 0.1, 0.0, -0.1, 0.02, 0.0, 0.01, 0.3, 1e4, 0.0]])
    u = np.array([[6.0, 3.0]])
    assert np.allclose(BatchPlant(params, x0).state_derivative(u), derivatives(x0, u, params), rtol=1e-14)


def test_closed_loop_records_what_the_law_commanded_and_stabilises(params):
    # A state feedback on the exact linear model (python-control LQR), 10 cm off centre.
    a, b = linear_model(params)
    gain, _, _ = control.lqr(a, b, np.diag([1e3, 1, 1e3, 1, 10, 0.1, 10, 0.1, 0, 0]), np.eye(2))
    calls = []

    def law(t, states):
        calls.append(t)
        return params.valve_neutral_voltage - states @ gain.T

    x0 = np.zeros((2, STATE_SIZE))
    x0[0, 0], x0[1, 2] = 0.1, -0.08
    result = run_closed_loop(params, x0, law, duration=3.0, control_period=5e-3)
    assert result.t.shape == (601,) and result.states.shape == (601, 2, STATE_SIZE)
    assert result.inputs.shape == (601, 2, 2)
    assert calls == pytest.approx(list(result.t))
    np.testing.assert_allclose(result.inputs[10], params.valve_neutral_voltage - result.states[10] @ gain.T)
    assert not result.left_plate.any() and np.all(np.isnan(result.left_at))
    assert np.max(np.abs(result.states[-1, :, [0, 2]])) < 2e-3
