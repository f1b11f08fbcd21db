"""The nonlinear plant model: physics, signs, linearization, parameter validation."""

import math
from dataclasses import replace

import numpy as np
import pytest
from pamplate_sim.plant import (
    AXIS_X,
    AXIS_Y,
    STATE_SIZE,
    PlantParams,
    ball_on_plate,
    derivatives,
    linear_model,
    load_plant_params,
    numerical_jacobian,
    pressure_rate,
    stack_params,
    total_energy,
)
from ros_processes import CONFIG
from scipy.integrate import solve_ivp
from scipy.linalg import expm


@pytest.fixture(scope="module")
def params():
    return load_plant_params(CONFIG / "plant.yaml")


def neutral(params):
    return np.full(2, params.valve_neutral_voltage)


def simulate(params, x0, u, duration, **options):
    return solve_ivp(lambda t, s: derivatives(s, u, params), (0.0, duration), x0, **options)


def test_equilibrium_level_centred_neutral_nothing_moves(params):
    assert np.array_equal(derivatives(np.zeros(STATE_SIZE), neutral(params), params), np.zeros(STATE_SIZE))
    result = simulate(params, np.zeros(STATE_SIZE), neutral(params), 5.0, method="DOP853", rtol=1e-10, atol=1e-14)
    assert np.max(np.abs(result.y)) == 0.0


#: [N m/rad] Tondu-Lopez at 1.5 bar and 0.2 m (plant.yaml's comment; its default is 0, the paper's)
MUSCLE_SPRING = 38.97


@pytest.mark.parametrize("spring", [False, True])
def test_energy_is_conserved_without_torque(params, spring):
    # dp = 0 and neutral valves keep dp = 0, so the muscles apply no torque but their
    # spring's; no friction in the model. DOP853 with rtol 1e-12, atol 1e-14 over 1 s of
    # large motion (without the spring the plate turns by ~0.5 rad, the ball rolls ~0.3 m):
    # the energy stays within 1e-10 of the kinetic energy it exchanges. A wrong sign in any
    # coupling term breaks this.
    params = params.with_springs(MUSCLE_SPRING, 0.6 * MUSCLE_SPRING) if spring else params.with_springs(0.0)
    x0 = np.array([0.02, 0.05, -0.03, 0.02, 0.01, -0.02, -0.005, 0.03, 0.0, 0.0])
    result = simulate(params, x0, neutral(params), 1.0, method="DOP853", rtol=1e-12, atol=1e-14, dense_output=True)
    states = result.sol(np.linspace(0.0, 1.0, 401)).T
    energy = total_energy(states, params)
    exchanged = np.ptp(total_energy(states * [0, 1, 0, 1, 0, 1, 0, 1, 0, 0], params))
    assert exchanged > 1e-3  # the test moves things
    assert np.max(np.abs(energy - energy[0])) < 1e-10 * exchanged
    if spring:  # the spring holds the plate near level, and its energy is part of the balance
        assert np.max(np.abs(states[:, 4])) < 0.02
        spring_energy = 0.5 * (params.muscle_stiffness_x * states[:, 4] ** 2
                               + params.muscle_stiffness_y * states[:, 6] ** 2)
        assert np.ptp(spring_energy) > 0.1 * exchanged
    else:
        assert np.max(np.abs(states[:, 4])) > 0.3


def test_energy_check_detects_the_papers_eq9_spin(params):
    # Evaluating the energy with the paper's spin xdot/r (no -thdot) on our trajectory
    # is not conserved: the correction of Eq. 9 is physics, not bookkeeping.
    x0 = np.array([0.0, 0.1, 0.0, 0.0, 0.0, 0.5, 0.0, 0.0, 0.0, 0.0])
    result = simulate(params, x0, neutral(params), 0.2, method="DOP853", rtol=1e-12, atol=1e-14, dense_output=True)
    states = result.sol(np.linspace(0.0, 0.2, 101)).T
    jb = params.ball_inertia
    vel, rate = states[:, 1], states[:, 5]
    papers = total_energy(states, params) - 0.5 * jb * (vel / params.ball_radius - rate) ** 2
    papers += 0.5 * jb * (vel / params.ball_radius) ** 2
    assert np.ptp(total_energy(states, params)) < 1e-12
    assert np.ptp(papers) > 1e-6


def test_positive_valve_voltage_raises_the_plus_edge(params):
    # The paper's plate has no stiffness (a double integrator driven by dp), so a small
    # step for a short time: 0.2 V for 0.1 s tilts it by a few hundredths of a radian.
    params = params.with_springs(0.0)
    for k, (_, _, i_ang, i_rate, i_dp) in enumerate((AXIS_X, AXIS_Y)):
        u = neutral(params).copy()
        u[k] += 0.2
        final = simulate(params, np.zeros(STATE_SIZE), u, 0.1, method="DOP853", rtol=1e-9, atol=1e-12).y[:, -1]
        assert final[i_dp] > 0.5 * 0.2 * params.valve_gains[k]  # towards K_v (u - 5 V)
        assert 0.01 < final[i_ang] < 0.2 and final[i_rate] > 0  # + edge raised
        other = AXIS_Y if k == 0 else AXIS_X
        assert np.all(final[list(other)] == 0.0)  # the other axis does not move


def test_ball_rolls_downhill(params):
    params = params.with_springs(0.0)  # the plate stays where it is put
    for i_pos, i_vel, i_ang, _, _ in (AXIS_X, AXIS_Y):
        tilted = np.zeros(STATE_SIZE)
        tilted[i_ang] = 0.05  # + edge up, plate at rest
        rates = derivatives(tilted, neutral(params), params)
        assert rates[i_vel] == pytest.approx(-5 / 7 * params.gravity * math.sin(0.05), rel=0.02)
        final = simulate(params, tilted, neutral(params), 0.2, method="DOP853", rtol=1e-9, atol=1e-12).y[:, -1]
        assert final[i_pos] < -0.005 and final[i_vel] < 0  # 1/2 (5/7 g th) t^2 = 7 mm


def test_valve_input_is_clipped_and_pressure_held_at_its_limit(params):
    dp = np.zeros(2)
    assert np.array_equal(pressure_rate(dp, [20.0, -3.0], params), pressure_rate(dp, [10.0, 0.0], params))
    at_limit = np.full(2, params.pressure_difference_limit)
    strong = params.with_valve_gains(2.0e5)  # 5 V x 2 bar/V asks for 10 bar > 6 bar limit
    assert np.array_equal(pressure_rate(at_limit, [10.0, 10.0], strong), [0.0, 0.0])
    assert np.all(pressure_rate(at_limit, [5.0, 5.0], strong) < 0)


def test_antagonistic_pair_torque_is_lever_times_force_difference(params):
    # Tondu-Lopez static force of one muscle at contraction eps0 and gauge pressure p.
    def force(p):
        a0, e0 = params.braid_angle, params.initial_contraction
        bracket = 3 * (1 - e0) ** 2 / math.tan(a0) ** 2 - 1 / math.sin(a0) ** 2
        return math.pi * params.muscle_diameter**2 / 4 * p * bracket

    p_a, p_b = 4.0e5, 1.5e5
    torque = params.lever_arm * (force(p_a) - force(p_b))
    assert params.torque_gain * (p_a - p_b) == pytest.approx(torque, rel=1e-12)
    # About 370 N at 6 bar and eps0 = 0.1 for a DMSP-10 (Festo: 630 N at 6 bar, eps = 0).
    assert 200 < force(6e5) < 630


def test_numerical_jacobian_matches_closed_form(params):
    a, b = linear_model(params)
    a_num, b_num = numerical_jacobian(params)
    assert np.allclose(a_num, a, rtol=1e-7, atol=1e-9)
    assert np.allclose(b_num, b, rtol=1e-7, atol=0)


def test_papers_simplified_model_drops_only_ball_weight_couplings(params):
    params = params.with_springs(0.0)  # the paper's muscles are no spring
    a, b = linear_model(params)
    a_s, b_s = linear_model(params, simplified=True)
    assert np.array_equal(b, b_s)
    kept = a_s != 0
    # Kept entries differ by the ball's share of the plate inertia, m_b r^2 / J_p ~ 4e-4.
    ratio = params.ball_mass * params.ball_radius**2 / params.plate_inertia_y
    assert np.allclose(a_s[kept], a[kept], rtol=2 * ratio, atol=0)
    # Dropped: the ball weight's torque on the plate, m_b g x / J_p, and its echo in the
    # ball equation; these are what give the full model its poles near +-3.5 rad/s.
    dropped = ~kept & (a != 0)
    for i_pos, i_vel, _, i_rate, _ in (AXIS_X, AXIS_Y):
        inertia = params.plate_inertia_x if i_pos == 0 else params.plate_inertia_y
        assert a[i_rate, i_pos] == pytest.approx(-params.ball_mass * params.gravity / inertia, rel=0.01)
        assert dropped[i_rate, i_pos] and dropped[i_vel, i_pos]
    assert np.count_nonzero(np.abs(a[dropped]) > 1e-12) == 4
    unstable = np.sort(np.linalg.eigvals(a).real)[-2:]
    assert np.all((unstable > 3.0) & (unstable < 4.5))


def test_small_signal_response_matches_linear_model(params):
    a, b = linear_model(params)
    x0 = np.zeros(STATE_SIZE)
    x0[[0, 2]] = [1e-3, -5e-4]
    du = np.array([0.02, -0.01])  # [V] off neutral
    duration = 0.5
    nonlinear = simulate(params, x0, neutral(params) + du, duration, method="DOP853", rtol=1e-11, atol=1e-15).y[:, -1]
    # Exact linear response to a step input: augmented matrix exponential.
    m = np.zeros((STATE_SIZE + 2, STATE_SIZE + 2))
    m[:STATE_SIZE, :STATE_SIZE], m[:STATE_SIZE, STATE_SIZE:] = a, b
    linear = (expm(m * duration) @ np.concatenate([x0, du]))[:STATE_SIZE]
    assert np.max(np.abs(linear[[0, 2]] - x0[[0, 2]])) > 1e-3  # it moved (unstable, driven)
    np.testing.assert_allclose(nonlinear, linear, rtol=0.01, atol=1e-9)


def test_the_muscle_spring_is_in_the_linear_model(params):
    # theta_ddot / theta of the full model: the spring's -k / J beside the ball's m_b g r / J
    params = params.with_springs(MUSCLE_SPRING)
    a, _ = linear_model(params)
    a_free, _ = linear_model(params.with_springs(0.0))
    for _, _, i_ang, i_rate, _ in (AXIS_X, AXIS_Y):
        change = a[:, i_ang] - a_free[:, i_ang]
        assert change[i_rate] < 0 and np.count_nonzero(change) == 2  # plate and (through c) ball
    # the fastest open-loop poles: the spring's natural frequency sqrt(k / J_p), 45 rad/s on y
    assert np.sqrt(params.muscle_stiffness_y / params.plate_inertia_y) == pytest.approx(
        np.abs(np.linalg.eigvals(a)).max(), rel=0.05
    )


def test_each_muscle_pair_is_its_own_spring(params):
    # beam x's spring only in beam x's rows, beam y's only in y's, in the linear model and the
    # nonlinear one (a stiffer x pair returns a tilted x faster; y as without a spring)
    a_free, _ = linear_model(params.with_springs(0.0))
    a_x, _ = linear_model(params.with_springs(MUSCLE_SPRING, 0.0))
    a_y, _ = linear_model(params.with_springs(0.0, MUSCLE_SPRING))
    np.testing.assert_array_equal((a_x - a_free)[list(AXIS_Y)], 0.0)
    np.testing.assert_array_equal((a_y - a_free)[list(AXIS_X)], 0.0)
    assert (a_x - a_free)[AXIS_X[3], AXIS_X[2]] < 0 and (a_y - a_free)[AXIS_Y[3], AXIS_Y[2]] < 0
    tilted = np.zeros(STATE_SIZE)
    tilted[[AXIS_X[2], AXIS_Y[2]]] = 0.01
    both = [derivatives(tilted, neutral(params), p) for p in (params.with_springs(MUSCLE_SPRING, 0.0),
                                                              params.with_springs(0.0))]
    assert both[0][AXIS_X[3]] < both[1][AXIS_X[3]]
    assert both[0][AXIS_Y[3]] == both[1][AXIS_Y[3]]


def test_ball_on_plate_edges(params):
    s = np.zeros((4, STATE_SIZE))
    s[:, 0] = [0.0, params.plate_width / 2, params.plate_width / 2 + 1e-6, 0.0]
    s[3, 2] = -params.plate_length / 2 - 1e-6
    assert ball_on_plate(s, params).tolist() == [True, True, False, False]


@pytest.mark.parametrize(
    "name, value, words",
    [
        ("ball_mass", -0.067, "plant.ball_mass must be positive"),
        ("valve_time_constant", 0.0, "plant.valve_time_constant must be positive"),
        ("plate_mass", float("nan"), "plant.plate_mass must be finite"),
        ("braid_angle", 1.6, "plant.braid_angle"),
        ("valve_neutral_voltage", 11.0, "plant.valve_neutral_voltage"),
        ("gravity", "9.81", "plant.gravity must be a number"),
    ],
)
def test_bad_parameter_is_refused_by_name(params, name, value, words):
    values = {f: getattr(params, f) for f in params.__dataclass_fields__}
    values[name] = value
    with pytest.raises(ValueError, match=words.replace(".", r"\.")):
        PlantParams.from_mapping(values)


def test_unknown_or_missing_parameter_is_named(params):
    values = {f: getattr(params, f) for f in params.__dataclass_fields__}
    with pytest.raises(ValueError, match="plant.ball_mas"):
        PlantParams.from_mapping({**values, "ball_mas": 1.0})
    del values["lever_arm"]
    with pytest.raises(ValueError, match="plant.lever_arm"):
        PlantParams.from_mapping(values)


def test_stacked_parameters_broadcast_per_plant(params):
    heavy = replace(params, ball_mass=0.2, lever_arm=0.08)
    both = stack_params([params, heavy])
    states = np.tile([0.05, 0.1, -0.02, 0.0, 0.01, 0.2, 0.0, -0.1, 1e4, -2e4], (2, 1))
    u = np.array([[6.0, 4.0], [3.0, 7.5]])
    together = derivatives(states, u, both)
    assert np.allclose(together[0], derivatives(states[0], u[0], params), rtol=1e-14)
    assert np.allclose(together[1], derivatives(states[1], u[1], heavy), rtol=1e-14)


def test_each_valve_has_its_own_gain(params):
    """valve_gain_x drives dp_x and valve_gain_y dp_y, in the linear model, the nonlinear one and the
    batch simulator with effects (N plants, each pair of gains its own)."""
    from pamplate_sim.batch import BatchPlant
    from pamplate_sim.effects import PlantEffects

    unlike = params.with_valve_gains(1.0e5, 2.0e5)
    tau = unlike.valve_time_constant
    _, b = linear_model(unlike)
    np.testing.assert_allclose(b[[8, 9], [0, 1]], np.array([1.0e5, 2.0e5]) / tau)
    np.testing.assert_allclose(numerical_jacobian(unlike)[1], b, rtol=1e-6, atol=1e-6)
    u = neutral(unlike) + 0.1
    for states in (np.zeros(STATE_SIZE), np.zeros((3, STATE_SIZE))):  # one state, and a batch of three
        np.testing.assert_allclose(derivatives(states, u, unlike)[..., 8:],
                                   np.broadcast_to(np.array([1.0e4, 2.0e4]) / tau, states.shape[:-1] + (2,)))
    np.testing.assert_allclose(pressure_rate(np.zeros(2), u, unlike), np.array([1.0e4, 2.0e4]) / tau)
    plants = [unlike, params.with_valve_gains(3.0e5, 0.5e5)]
    for effects in (None, PlantEffects(gain_asymmetry=0.0)):
        batch = BatchPlant(plants, np.zeros((2, STATE_SIZE)), effects=effects)
        np.testing.assert_allclose(batch.state_derivative(np.tile(u, (2, 1)))[:, 8:],
                                   np.array([[1.0e4, 2.0e4], [3.0e4, 0.5e4]]) / tau, rtol=1e-12)
