"""The MPC law on its own (no loop, no ROS): LQR when unconstrained, its limits, its fallback."""

from dataclasses import replace

import numpy as np
import pytest
from pamplate_control.config import build_law, load_controller_config
from pamplate_control.feedforward import feedforward_from_model
from pamplate_control.law import LawInput, LqrLaw
from pamplate_control.mpc import MpcLaw
from pamplate_sim.plant import load_plant_params
from ros_processes import CONFIG

PARAMS = load_plant_params(CONFIG / "plant.yaml")
CONFIG_MPC = replace(load_controller_config(CONFIG / "controller.yaml"), law="mpc")
THETA = (4, 6)
X0, U0 = np.zeros(10), np.zeros(2)  # the centre, neutral valves (read only)


def mpc_law(params=PARAMS, **limits) -> MpcLaw:
    """The configured MPC; a generous time budget unless given (solve times are not tested here)."""
    limits.setdefault("time_budget", 1.0)
    return build_law(params, replace(CONFIG_MPC, mpc=replace(CONFIG_MPC.mpc, **limits)))


def holding(x_ref, u_ff=U0):
    """A preview of a reference that stays at (x_ref, u_ff)."""
    return lambda offsets: (np.tile(x_ref, (len(offsets), 1)), np.tile(u_ff, (len(offsets), 1)))


def linear_run(law, x0, steps, x_ref=X0, u_ff=U0, params=PARAMS):
    """The law on its own linear ZOH model (the valve range applied as the loop does): outputs, states."""
    d = law.design
    low, high = params.valve_min_voltage - 5.0, params.valve_max_voltage - 5.0
    x, applied, outputs, states = np.array(x0, float), np.zeros(2), [], []
    for _ in range(steps):
        out = law.command(LawInput(x.copy(), x_ref, u_ff, applied.copy(), holding(x_ref, u_ff)))
        applied = np.clip(out.u, low, high)
        x = d.ad @ x + d.bd @ applied
        outputs.append(out)
        states.append(x)
    return outputs, np.array(states)


def static_reference(law, position):
    """x_ref and u_ff of a ball held still at ``position`` (x, y): an equilibrium of the model."""
    feedforward = feedforward_from_model(law.design.a, law.design.b)
    derivatives = np.zeros((5, 2))
    derivatives[0] = position
    return feedforward.reference(derivatives)


@pytest.mark.parametrize("position", [(0.0, 0.0), (0.05, -0.03)])
def test_unconstrained_it_gives_the_lqr_command(position):
    """Near the reference nothing is active: every period's command is the LQR's, warm starts included."""
    law = mpc_law(tolerance=1e-6)
    lqr = LqrLaw(law.design)
    x_ref, u_ff = static_reference(law, position)
    x0 = x_ref.copy()
    x0[[0, 2]] += (0.01, -0.008)
    x0[[1, 5]] += (0.02, -0.05)
    outputs, states = linear_run(law, x0, 60, x_ref, u_ff)
    x = np.vstack([x0, states[:-1]])
    for out, state in zip(outputs, x, strict=True):
        expected = lqr.command(LawInput(state, x_ref, u_ff, np.zeros(2), holding(x_ref, u_ff))).u
        assert not out.fell_back and not out.constraint_active and out.iterations == 0  # no solve needed
        np.testing.assert_allclose(out.u, expected, atol=1e-9)  # [V], the closed form
    assert np.abs(outputs[0].u - u_ff).max() > 0.05  # a real correction, not a trivially zero command


def test_without_a_binding_limit_the_closed_form_is_the_solvers_optimum():
    """A period in which no limit binds takes the QP's solution in closed form, without a solve.
    Here the preview is no trajectory of the model (the set-point steps 2 cm along x after
    0.05 s, with no feedforward), so the optimum anticipates it and is not the LQR command:
    OSQP's solution of the same QP must agree with the closed form."""
    law = mpc_law(tolerance=1e-7)
    x0 = np.zeros(10)
    x0[[0, 3]] = (0.004, -0.01)

    def stepping(offsets):
        x_ref = np.zeros((len(offsets), 10))
        x_ref[np.asarray(offsets) >= 0.05, 0] = 0.02
        return x_ref, np.zeros((len(offsets), 2))

    law_input = LawInput(x0, X0, U0, U0, stepping)
    closed = law.command(law_input)
    solved = law._command(law_input, closed_form=False, budget=1.0)
    assert closed.iterations == 0 and solved.iterations > 0  # no solve, and a solve
    np.testing.assert_allclose(closed.u, solved.u, atol=1e-4)  # [V]
    assert not closed.constraint_active and not solved.constraint_active and not solved.fell_back
    lqr = LqrLaw(law.design).command(law_input).u
    assert np.abs(closed.u - lqr).max() > 0.05  # the step ahead changes the command


def test_from_far_it_holds_the_plate_angle_where_the_lqr_passes_it():
    law = mpc_law()
    x0 = np.zeros(10)
    x0[0] = 0.1
    outputs, states = linear_run(law, x0, 200)
    lqr_outputs, lqr_states = linear_run(LqrLaw(law.design), x0, 200)
    assert np.abs(lqr_states[:, THETA]).max() > 0.15  # this LQR alone tilts far past the limit
    assert np.abs(states[:, THETA]).max() <= law.limits.max_angle * 1.02  # soft: within 2 % (1.5 % measured)
    assert any(o.constraint_active for o in outputs)
    assert not any(o.fell_back for o in outputs)
    assert np.abs(states[-1, [0, 2]]).max() < 0.005  # and it still gets there (1 s)


def test_the_tail_brakes_in_time_from_fifteen_centimetres():
    """With the plate at its limit the ball comes in fast; past the 0.15 s horizon the terminal
    LQR would brake with more angle than there is. The tail's checks see that in time (2.0 mm
    of overshoot measured); without them the ball overshoots by 20 mm (beyond the 5 mm band)."""
    x0 = np.zeros(10)
    x0[0] = 0.15
    overshoot = {}
    for tail in (CONFIG_MPC.mpc.tail, 0.0):
        law = mpc_law(tail=tail)
        outputs, states = linear_run(law, x0, 300)
        overshoot[tail] = -states[:, 0].min()
        assert np.abs(states[:, THETA]).max() <= law.limits.max_angle * 1.03
        assert not any(o.fell_back for o in outputs)
    assert CONFIG_MPC.mpc.tail > 0
    assert overshoot[CONFIG_MPC.mpc.tail] < 0.004 and overshoot[0.0] > 0.01, overshoot


def test_valve_range_and_slew_hold_under_saturation():
    """A narrow valve (+-0.5 V) and a slew limit: the LQR asks for more, the MPC never does."""
    narrow = replace(PARAMS, valve_min_voltage=4.5, valve_max_voltage=5.5)
    slew = 40.0  # [V/s]: 0.2 V per period
    law = mpc_law(narrow, slew_rate=slew)
    x0 = np.zeros(10)
    x0[0], x0[2] = 0.1, -0.06
    outputs, states = linear_run(law, x0, 300, params=narrow)
    u = np.array([o.u for o in outputs])
    lqr_first = LqrLaw(law.design).command(LawInput(x0, X0, U0, U0, holding(X0))).u
    assert np.abs(lqr_first).max() > 1.0  # the unconstrained command would saturate
    assert np.abs(u).max() <= 0.5 + 1e-12  # hard
    assert np.abs(np.diff(np.vstack([np.zeros(2), u]), axis=0)).max() <= slew * law.design.period + 1e-12
    assert np.abs(u).max() > 0.49  # and used
    assert not any(o.fell_back for o in outputs)
    assert np.abs(states[:, THETA]).max() <= law.limits.max_angle * 1.01
    assert np.abs(states[-1, [0, 2]]).max() < 0.01


def test_out_of_time_it_falls_back_to_the_lqr_command():
    law = mpc_law(time_budget=1e-9)
    x0 = np.zeros(10)
    x0[0] = 0.05
    out = law.command(LawInput(x0, X0, U0, U0, holding(X0)))
    assert out.fell_back
    # the controller's own LQR (bryson.*), gentler than the MPC's terminal design
    own = build_law(PARAMS, replace(CONFIG_MPC, law="lqr"))
    expected = own.command(LawInput(x0, X0, U0, U0, holding(X0))).u
    assert np.abs(LqrLaw(law.design).command(LawInput(x0, X0, U0, U0, holding(X0))).u - expected).max() > 0.1
    np.testing.assert_array_equal(out.u, expected)
    in_time = mpc_law().command(LawInput(x0, X0, U0, U0, holding(X0)))
    assert not in_time.fell_back and in_time.iterations > 0


def test_a_second_axis_solve_gets_what_is_left_of_the_budget(monkeypatch):
    """Both axes solve when both limits bind (put down 10 cm off on x and on y); the second
    solve is held to the period's budget less the time taken already. A clock that advances
    a whole budget per reading leaves the second nothing: that period falls back, while one
    in which x alone solves does not."""
    from types import SimpleNamespace

    import pamplate_control.mpc as mpc_module

    law = mpc_law()
    readings = iter(np.arange(1000) * law.limits.time_budget)
    monkeypatch.setattr(mpc_module, "time", SimpleNamespace(perf_counter=lambda: float(next(readings))))
    x0 = np.zeros(10)
    x0[0] = 0.1
    along_x = law.command(LawInput(x0, X0, U0, U0, holding(X0)))
    assert along_x.iterations > 0 and not along_x.fell_back
    law.reset()
    x0[2] = 0.1
    diagonal = law.command(LawInput(x0, X0, U0, U0, holding(X0)))
    assert diagonal.fell_back


def test_a_ctrl_c_during_a_solve_reaches_the_process():
    """OSQP catches SIGINT while it solves; the law passes it on (the launcher's stop of a
    controller in the middle of a solve was lost, and the node was killed 10 s later)."""
    import signal
    import threading

    # a solve that runs to OSQP's iteration limit, long (0.1 s or more) against the timer's
    # 10 ms on a busy machine (a 30-period axis's solve, 60 ms, ended before it once)
    law = mpc_law(tolerance=1e-12, horizon=100)
    x0 = np.zeros(10)
    x0[0] = 0.1
    seen = []
    previous = signal.signal(signal.SIGINT, lambda *_: seen.append(True))
    try:
        threading.Timer(0.01, signal.raise_signal, (signal.SIGINT,)).start()
        out = law.command(LawInput(x0, X0, U0, U0, holding(X0)))
    finally:
        signal.signal(signal.SIGINT, previous)
    assert out.fell_back  # interrupted: this period gets the LQR command
    assert seen == [True]


@pytest.mark.parametrize(
    "change, reason",
    [
        (dict(mpc=dict(edge_margin=0.2)), "mpc.edge_margin 0.2 m leaves no room"),
        (dict(mpc=dict(horizon=10.5)), "mpc.horizon must be a whole number"),
        (dict(mpc=dict(tail=12.5)), "mpc.tail must be a whole number"),
        (dict(mpc=dict(tail_stride=0.0)), "mpc.tail_stride must be a positive"),
        (dict(mpc=dict(time_budget=0.0)), "mpc.time_budget must be a positive"),
        (dict(mpc_bryson=dict(voltage=-1.0)), "bryson.voltage must be a positive"),
    ],
)
def test_a_bad_design_is_refused_with_the_reason(change, reason):
    with pytest.raises(ValueError, match=reason):
        config = replace(CONFIG_MPC, **{k: replace(getattr(CONFIG_MPC, k), **v) for k, v in change.items()})
        build_law(PARAMS, config)


def test_weights_that_couple_the_axes_are_refused():
    """The QP is solved per axis: a design whose weights couple x and y would not separate."""
    design = mpc_law().design
    q = design.q.copy()
    q[0, 2] = q[2, 0] = 0.5 * np.sqrt(q[0, 0] * q[2, 2])  # x and y positions (still positive definite)
    with pytest.raises(ValueError, match="couple the axes"):
        MpcLaw(replace(design, q=q), PARAMS, CONFIG_MPC.mpc)


def test_the_preview_is_the_set_point_carried_forward_step_by_step():
    """The loop's preview, evaluated for the whole horizon at once, equals its one-time carry
    forward at each offset, including the hold once the set-point is older than the timeout."""
    from pamplate_control.config import build_loop
    from pamplate_control.trajectories import Circle

    loop = build_loop(PARAMS, CONFIG_MPC)
    loop.reference(1.0, Circle(0.0, 0.0, 0.1, 10.0).sample(1.0))
    loop._accept(1.0)  # a set-point is taken (checked) at the next period
    offsets = np.array([0.0, 0.05, 0.1, 0.15, 0.25, 0.4])  # the last two past reference_timeout (0.2 s)
    x_ref, u_ff = loop._preview(1.0)(offsets)
    for k, offset in enumerate(offsets):
        x_one, u_one = loop._reference_state(loop._reference_at(1.0 + offset))
        np.testing.assert_allclose(x_ref[k], x_one, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(u_ff[k], u_one, rtol=1e-12, atol=1e-15)
    assert not np.allclose(x_ref[1], x_ref[0])  # carried forward along the circle
    np.testing.assert_array_equal(x_ref[-1], x_ref[-2])  # stale: held still
