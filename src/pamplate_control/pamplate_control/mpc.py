"""Linear model predictive control on the ZOH model at the control rate, solved with OSQP.

No ROS here. Each period :class:`MpcLaw` solves, over ``horizon`` periods from the state
at the time the command takes effect (``LawInput.state``: the loop's predictor already
covers the transport delay),

    min  sum_k (x_k - r_k)' Q (x_k - r_k) + (u_k - f_k)' R (u_k - f_k) + (x_N - r_N)' P (x_N - r_N)
         + slack_weight * (sum(s) + sum(s^2))
    s.t. x_{k+1} = Ad x_k + Bd u_k,  x_0 = x_hat,
         valve range (hard), |u_k - u_{k-1}| <= slew_rate * period (hard, if slew_rate > 0),
         |theta_k| <= max_angle + s,  |position_k| <= half plate - edge_margin + s,  s >= 0,
         |theta of Acl^j e_N| <= max_angle + s_tail, j = tail_stride, 2 tail_stride, .. <= tail
         (the tail: the terminal LQR's own prediction past the horizon, Acl = Ad - Bd K, e = x - r;
         one slack per axis),

with (r_k, f_k) the reference preview and P the Riccati solution of the LQR design
(``design``, gain K). The inputs are written as the LQR's plus a correction,
u_k = f_k - K e_k + v_k with e_k = x_k - r_k: in these variables the cost is
e_0' P e_0 + sum_k v_k' (R + Bd' P Bd) v_k (plus the reference's small mismatch with the
model), as well conditioned as a QP can be, where the open-loop form (u_k free) on this
open-loop unstable plant took OSQP 55-60 iterations even at rest. Without an active
constraint v = 0: the first move is the LQR command. The model, the weights and the limits
do not couple the axes, so the QP is two, one per axis and valve (``_AxisQp``), each
sparse (errors and corrections both variables), set up and factorised once per design,
and everything below is per axis. A period first tries
the QP's solution with no inequality active (closed form, linear in the model rows'
bounds: one matrix per design); if it meets every limit it is the optimum and OSQP is not
called, which with the ball near its set-point is most periods. Otherwise the period
updates the bounds and warm-starts OSQP from the previous solution shifted by one period. A
solve not done within ``time_budget`` (OSQP's time limit), or failed, gives the LQR
command and ``fell_back``: that of the controller's own LQR design (``bryson.*``), not of
the MPC's aggressive weights, which without the limits tilted the plate to 0.4 rad from
10 cm when a loaded machine made solves late.
"""

from __future__ import annotations

import math
import signal
import time
from dataclasses import dataclass

import numpy as np
import osqp
import scipy.sparse as sp
from pamplate_runtime.config import documented
from pamplate_sim.plant import AXIS_X, AXIS_Y, PlantParams
from scipy.linalg import solve_discrete_are

from pamplate_control.law import LawInput, LawOutput
from pamplate_control.lqr import LqrDesign

ANGLE_STATES = (AXIS_X[2], AXIS_Y[2])
POSITION_STATES = (AXIS_X[0], AXIS_Y[0])
#: OSQP step size, fixed so the KKT matrix is factorised once per design (an adaptive one
#: refactorises). Measured in the batch closed loop (sensor noise, estimator), at rest and
#: from 10 cm, iterations median / p99: 0.3: 45 / 56 and 35 / 55; 0.5: 75 / 95 and 55 / 91;
#: 1.0: 150 / 185 at rest. (Noise-free, on the linear model alone, 1.0 looked best: that
#: misled a first tuning into a step size that ran out of time in the node.)
RHO = 0.3
#: [s] OSQP's time limit until the first solve (which is charged the factorisation) is done.
SETUP_TIME_LIMIT = 1.0
#: Iterations between OSQP's termination checks (default 25: a solve took 25 at least).
CHECK_EVERY = 5


@dataclass(frozen=True)
class MpcLimits:
    """The MPC's horizon, constraints and solver budget (its weights: ``mpc.bryson.*``)."""

    horizon: float = documented("periods", "prediction horizon in control periods (an integer)")
    max_angle: float = documented("rad", "plate angle limit (soft: a slack keeps the QP feasible)")
    edge_margin: float = documented("m", "ball centre to plate edge, at least (soft)")
    slew_rate: float = documented("V/s", "largest valve voltage change per second (hard); 0: no limit")
    tail: float = documented(
        "periods", "plate angle limit checked this far past the horizon under the terminal LQR (soft); 0: not"
    )
    tail_stride: float = documented("periods", "the tail's checks this many periods apart")
    slack_weight: float = documented("-", "penalty per unit of violation of a soft limit (linear and squared)")
    tolerance: float = documented("-", "OSQP absolute and relative tolerance (the QP is scaled by the weights)")
    time_budget: float = documented("s", "longest solve; past it the LQR command is used for that period")

    def __post_init__(self) -> None:
        for name, value in vars(self).items():
            if not math.isfinite(value) or value < 0 or (value == 0 and name not in ("slew_rate", "tail")):
                raise ValueError(f"mpc.{name} must be a positive number, got {value}")
        for name in ("horizon", "tail", "tail_stride"):
            if getattr(self, name) != int(getattr(self, name)):
                raise ValueError(f"mpc.{name} must be a whole number of periods, got {getattr(self, name)}")


def _blocks(offset: int, count: int, size: int) -> np.ndarray:
    """Indices of item k+1 for each item k of ``count`` blocks of ``size`` (the last kept)."""
    item = np.minimum(np.arange(count) + 1, count - 1)
    return (offset + item[:, None] * size + np.arange(size)).ravel()


class _AxisQp:
    """The QP above for one axis, its states and its valve: the model, the weights and the
    limits do not couple the axes, so the QP separates into two of half the size, and a period
    solves only the axis whose limit binds (a ball put down off centre along x: x alone)."""

    def __init__(self, design: LqrDesign, limits: MpcLimits, states: list[int], inputs: list[int], half: float,
                 valve: tuple[float, float]):
        """``half`` [m]: the edge limit of this axis's position; ``valve`` [V off neutral]: the range."""
        self._states, self.inputs = states, inputs
        n, m, horizon = len(states), len(inputs), int(limits.horizon)
        self._n, self._m, self._horizon = n, m, horizon
        # Scaled variables (x = sx * xs, u = su * us): metres and pascals are ten decades apart.
        model, weights = np.ix_(states, states), np.ix_(inputs, inputs)
        q, r = design.q[model], design.r[weights]
        q_diag, r_diag = np.diag(q), np.diag(r)
        self._sx = np.where(q_diag > 0, 1.0 / np.sqrt(np.where(q_diag > 0, q_diag, 1.0)), 1.0)
        self._su = 1.0 / np.sqrt(r_diag)
        ad = design.ad[model] * self._sx[None, :] / self._sx[:, None]
        bd = design.bd[np.ix_(states, inputs)] * self._su[None, :] / self._sx[:, None]
        qs = q * np.outer(self._sx, self._sx)
        rs = r * np.outer(self._su, self._su)
        try:
            ps = solve_discrete_are(ad, bd, qs, rs)
        except (ValueError, np.linalg.LinAlgError) as error:
            raise ValueError(f"mpc: no terminal cost (Riccati equation): {error}") from None
        self._qs, self._rs, self._ps = qs, rs, ps
        # K from this P (as control.dlqr's, to its precision): with it, v = 0 is the LQR exactly.
        self._gain = np.linalg.solve(rs + bd.T @ ps @ bd, bd.T @ ps @ ad)
        self._ad, self._bd = ad, bd
        closed = ad - bd @ self._gain

        # Variables: e_0..e_N, v_0..v_{N-1}, a slack per soft limit, axis and step (one per
        # limit for the whole horizon took twice the iterations).
        nx, nu = (horizon + 1) * n, horizon * m
        self._angles = [i for i, state in enumerate(states) if state in ANGLE_STATES]  # of this axis's states
        positions = [i for i, state in enumerate(states) if state in POSITION_STATES]
        soft = [(self._angles, limits.max_angle), (positions, half)]
        self._soft_states = [state for group, _ in soft for state in group]
        per_step = len(self._soft_states)
        # The tail: the plate angle of the terminal LQR's own prediction from e_N, every
        # tail_stride periods up to mpc.tail past the horizon, one slack per axis for it all.
        tail_steps = np.arange(limits.tail_stride, limits.tail + 1, limits.tail_stride, dtype=int)
        angle = np.zeros((len(self._angles), n))
        angle[np.arange(len(self._angles)), self._angles] = 1.0
        tail = np.vstack([angle @ np.linalg.matrix_power(closed, j) for j in tail_steps]) if len(tail_steps) else None
        nt = len(self._angles) if tail is not None else 0
        ns = horizon * per_step
        size = nx + nu + ns + nt
        self._e_slice, self._v_slice = slice(0, nx), slice(nx, nx + nu)

        # Cost of (e, v): e'(Q + K'RK)e - 2 e'K'R v + v'R v per stage, e_N' P e_N at the end.
        gain_t_r = self._gain.T @ rs
        errors = sp.block_diag([sp.kron(sp.eye(horizon), qs + gain_t_r @ self._gain), ps])
        cross = sp.vstack([sp.kron(sp.eye(horizon), -gain_t_r), sp.csr_matrix((n, nu))])
        corrections = sp.kron(sp.eye(horizon), rs)
        slacks = limits.slack_weight * sp.eye(ns + nt)
        cost = sp.bmat([[errors, cross, None], [cross.T, corrections, None], [None, None, slacks]])
        cost = sp.triu(cost, format="csc")  # OSQP takes the upper triangle
        self._q = np.zeros(size)
        self._q[nx + nu :] = limits.slack_weight

        # Constraint blocks (matrix, steps): each step's rows alike, for the shift.
        def padded(*columns):
            matrix = sp.hstack(columns)
            return sp.hstack([matrix, sp.csr_matrix((matrix.shape[0], size - matrix.shape[1]))])

        first_n = sp.hstack([sp.eye(horizon), sp.csr_matrix((horizon, 1))])  # e_0..e_{N-1} of e_0..e_N
        inputs = padded(sp.kron(first_n, -self._gain), sp.kron(sp.eye(horizon), sp.eye(m)))  # u_k - f_k
        blocks = {  # the model: -e_0 = -(x_hat - r_0); Acl e_k + Bd v_k - e_{k+1} = -d_k
            "model": (padded(sp.kron(sp.eye(horizon + 1), -sp.eye(n)) + sp.kron(sp.eye(horizon + 1, k=-1), closed),
                             sp.kron(sp.vstack([sp.csr_matrix((1, horizon)), sp.eye(horizon)]), bd)), horizon + 1),
            "valve": (inputs, horizon),
        }
        self._slew_step = limits.slew_rate * design.period / self._su
        if limits.slew_rate > 0:  # u_0 - u_applied, u_k - u_{k-1}
            blocks["slew"] = (sp.kron(sp.eye(horizon) - sp.eye(horizon, k=-1), sp.eye(m)) @ inputs, horizon)
        pick = sp.csr_matrix((np.ones(per_step), (np.arange(per_step), self._soft_states)), shape=(per_step, n))
        value = sp.hstack([sp.csr_matrix((ns, n)), sp.kron(sp.eye(horizon), pick)])  # on e_1..e_N
        slack = sp.hstack([sp.csr_matrix((ns, nu)), sp.eye(ns)])
        blocks["soft_upper"], blocks["soft_lower"] = (padded(value, -slack), horizon), (padded(value, slack), horizon)
        if tail is not None:  # on e_N, and the tail's slacks
            on_last = sp.hstack([sp.csr_matrix((len(tail), nx - n)), tail, sp.csr_matrix((len(tail), nu + ns))])
            per_axis = sp.kron(np.ones((len(tail_steps), 1)), sp.eye(nt))
            blocks["tail_upper"], blocks["tail_lower"] = (padded(on_last, -per_axis), 1), (padded(on_last, per_axis), 1)
        blocks["slack_sign"] = (padded(sp.csr_matrix((ns, nx + nu)), sp.eye(ns)), horizon)
        if tail is not None:
            blocks["tail_sign"] = (padded(sp.csr_matrix((nt, nx + nu + ns)), sp.eye(nt)), 1)
        constraints = sp.vstack([a for a, _ in blocks.values()], format="csc")
        ends = np.cumsum([a.shape[0] for a, _ in blocks.values()])
        self._rows = {
            name: slice(end - a.shape[0], end) for (name, (a, _)), end in zip(blocks.items(), ends, strict=True)
        }
        self._bound = np.concatenate([np.broadcast_to(b, len(group)) for group, b in soft]) / self._sx[
            self._soft_states
        ]
        self._tail_bound = np.tile(limits.max_angle / self._sx[self._angles], len(tail_steps))
        self._u_low, self._u_high = valve[0] / self._su, valve[1] / self._su
        self._lower = np.zeros(constraints.shape[0])
        self._upper = np.zeros(constraints.shape[0])
        signs = slice(self._rows["slack_sign"].start, constraints.shape[0])
        self._lower[signs], self._upper[signs] = 0.0, np.inf
        for name in ("soft", "tail") if tail is not None else ("soft",):
            self._lower[self._rows[f"{name}_upper"]] = -np.inf
            self._upper[self._rows[f"{name}_lower"]] = np.inf
        # Every constraint but the model and the slacks' signs: what ``constraint_active`` reports.
        self._active_rows = slice(self._rows["valve"].start, signs.start)
        self._shift_y = np.concatenate(
            [_blocks(self._rows[name].start, steps, a.shape[0] // steps) for name, (a, steps) in blocks.items()]
        )
        self._shift_x = np.concatenate(
            [_blocks(0, horizon + 1, n), _blocks(nx, horizon, m), _blocks(nx + nu, horizon, per_step),
             np.arange(nx + nu + ns, size)]
        )
        # The QP's solution while no inequality binds, in closed form: the KKT system of the
        # cost and the model alone (slacks 0, their signs' multipliers -slack_weight), linear
        # in the model rows' bound b. A period whose solution of it meets every limit takes it
        # as is (it is then the QP's exact optimum): OSQP runs only when a limit binds.
        ev = slice(0, nx + nu)
        model_rows = constraints[self._rows["model"], ev]
        kkt = sp.bmat([[cost[ev, ev] + sp.triu(cost[ev, ev], k=1).T, model_rows.T], [model_rows, None]])
        rhs = np.vstack([np.zeros((nx + nu, model_rows.shape[0])), np.eye(model_rows.shape[0])])
        self._free = np.linalg.solve(kkt.toarray(), rhs)  # (e, v, model rows' y) = free @ b
        self._free_y = np.zeros(constraints.shape[0])
        self._free_y[signs] = -limits.slack_weight
        self._free_check = constraints[self._active_rows, ev] @ self._free[ev]  # the limits' rows of it
        self._free_v0 = self._free[nx : nx + self._m]
        # (x, y) of the last solve, or the model rows' bound of a closed-form period; None: cold
        self._previous: tuple[np.ndarray, np.ndarray] | np.ndarray | None = None
        self._solver = osqp.OSQP()
        try:
            self._solver.setup(
                cost,
                self._q,
                constraints,
                self._lower,
                self._upper,
                eps_abs=limits.tolerance,
                eps_rel=limits.tolerance,
                time_limit=SETUP_TIME_LIMIT,  # the first solve's run time includes the setup
                max_iter=4000,
                check_termination=CHECK_EVERY,
                # Residuals judged in OSQP's scaled variables (ours are scaled by the weights
                # already): in the periods that solve, iterations p95 / p99 35 / 85 against 75 / 156.
                scaled_termination=True,
                rho=RHO,
                adaptive_rho=False,
                polishing=False,
                verbose=False,
            )
        except (ValueError, osqp.OSQPException) as error:
            raise ValueError(f"mpc: OSQP refused the problem: {error}") from None
        self._time_limit = SETUP_TIME_LIMIT

    def reset(self) -> None:
        self._previous = None

    def _bounds(self, law_input: LawInput, x_ref: np.ndarray, u_ff: np.ndarray, e0: np.ndarray) -> None:
        """This period's bounds (scaled): the initial error, the reference's model mismatch,
        the valve range and slew around the feedforward, the soft limits around the reference."""
        n, rows = self._n, self._rows
        lower, upper = self._lower, self._upper
        mismatch = x_ref[:-1] @ self._ad.T + u_ff @ self._bd.T - x_ref[1:]  # d_k
        model = rows["model"]
        lower[model.start : model.start + n] = upper[model.start : model.start + n] = -e0
        lower[model.start + n : model.stop] = upper[model.start + n : model.stop] = -mismatch.ravel()
        lower[rows["valve"]] = (self._u_low - u_ff).ravel()
        upper[rows["valve"]] = (self._u_high - u_ff).ravel()
        if "slew" in rows:  # u_k - u_{k-1}, u_{-1} the command applied
            change = np.diff(u_ff, axis=0, prepend=(law_input.applied[self.inputs] / self._su)[None, :])
            lower[rows["slew"]] = (-self._slew_step - change).ravel()
            upper[rows["slew"]] = (self._slew_step - change).ravel()
        reference = x_ref[1:, self._soft_states]
        upper[rows["soft_upper"]] = (self._bound - reference).ravel()
        lower[rows["soft_lower"]] = (-self._bound - reference).ravel()
        if "tail_upper" in rows:  # around the reference's last angle (it is not known beyond)
            last = np.tile(x_ref[-1, self._angles], len(self._tail_bound) // len(self._angles))
            upper[rows["tail_upper"]] = self._tail_bound - last
            lower[rows["tail_lower"]] = -self._tail_bound - last

    def _hard_range(self, applied: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """[V off neutral] the valve range, within the slew limit of the command applied."""
        low, high = self._u_low * self._su, self._u_high * self._su
        if "slew" in self._rows:
            step = self._slew_step * self._su
            low, high = np.maximum(low, applied - step), np.minimum(high, applied + step)
        return low, high

    def _free_solution(self, bound: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(x, y) of the QP with no inequality active, for the model rows' ``bound``."""
        free = self._free @ bound
        z = np.zeros_like(self._q)
        z[: self._v_slice.stop] = free[: self._v_slice.stop]
        y = self._free_y.copy()
        y[self._rows["model"]] = free[self._v_slice.stop :]
        return z, y

    def closed_form(self, law_input: LawInput, u_ff: np.ndarray, e0: np.ndarray, bound: np.ndarray):
        """This axis's command [V off neutral] if no limit binds (the closed form is then the
        optimum, no solve), else None. Its (x, y), a warm start only if a later period solves,
        is computed then."""
        checked, rows = self._free_check @ bound, self._active_rows
        if np.all(checked >= self._lower[rows]) and np.all(checked <= self._upper[rows]):
            self._previous = bound
            u = (u_ff - self._gain @ e0 + self._free_v0 @ bound) * self._su
            return np.clip(u, *self._hard_range(law_input.applied[self.inputs]))
        return None

    def prepare(self, law_input: LawInput, x_ref: np.ndarray, u_ff: np.ndarray):
        """This period's bounds from the preview ``x_ref``, ``u_ff`` (all axes); (first
        feedforward, initial error, the model rows' bound) of this axis, scaled."""
        x_ref = x_ref[:, self._states] / self._sx
        u_ff = u_ff[: self._horizon, self.inputs] / self._su
        e0 = law_input.state[self._states] / self._sx - x_ref[0]
        self._bounds(law_input, x_ref, u_ff, e0)
        return u_ff[0], e0, self._lower[self._rows["model"]].copy()

    def solve(self, law_input: LawInput, u_ff: np.ndarray, e0: np.ndarray, bound: np.ndarray, time_limit: float):
        """(command [V off neutral] or None if the solve failed or ran out of ``time_limit``,
        iterations, a limit active): the QP by OSQP, warm-started."""
        if time_limit != self._time_limit:
            self._solver.update_settings(time_limit=max(time_limit, 1e-9))  # OSQP: > 0
            self._time_limit = time_limit
        self._solver.update(l=self._lower, u=self._upper)
        if self._previous is None:  # a cold start: this period's solution without limits
            self._solver.warm_start(*self._free_solution(bound))
        else:  # the previous period's, shifted by one period
            z, y = self._free_solution(self._previous) if isinstance(self._previous, np.ndarray) else self._previous
            self._solver.warm_start(x=z[self._shift_x], y=y[self._shift_y])
        result = self._solver.solve(raise_error=False)
        iterations = int(result.info.iter)
        if result.info.status_val == osqp.SolverStatus.OSQP_SIGINT:
            # OSQP takes SIGINT over while it solves and only stops: pass the Ctrl-C on to the
            # process's own handler (rclpy's), else a node asked to stop keeps running.
            signal.raise_signal(signal.SIGINT)
        if result.info.status_val != osqp.SolverStatus.OSQP_SOLVED:
            self._previous = None
            return None, iterations, False
        self._previous = (result.x.copy(), result.y.copy())
        v0 = result.x[self._v_slice.start : self._v_slice.start + self._m]
        u = (u_ff - self._gain @ e0 + v0) * self._su
        u = np.clip(u, *self._hard_range(law_input.applied[self.inputs]))  # exact, not just to OSQP's tolerance
        return u, iterations, bool(np.any(result.y[self._active_rows] != 0.0))


class MpcLaw:
    """The QP above, one per axis; ``command`` per period, ``reset`` for a cold start."""

    name = "mpc"

    def __init__(self, design: LqrDesign, params: PlantParams, limits: MpcLimits, fallback: LqrDesign | None = None):
        """``design``: the LQR of the MPC's weights (terminal cost); ``fallback``: the LQR whose
        command a period gets when the solve fails or runs out of time (default ``design``)."""
        self.design, self.limits = design, limits
        self._fallback = design if fallback is None else fallback
        half = (params.plate_width / 2 - limits.edge_margin, params.plate_length / 2 - limits.edge_margin)
        if min(half) <= 0:
            raise ValueError(f"mpc.edge_margin {limits.edge_margin} m leaves no room on the plate")
        axes = [list(AXIS_X), list(AXIS_Y)]
        inputs = [list(np.flatnonzero(np.any(design.bd[axis] != 0, axis=0))) for axis in axes]
        x, y = axes
        if (np.any(design.ad[np.ix_(x, y)]) or np.any(design.ad[np.ix_(y, x)]) or np.any(design.q[np.ix_(x, y)])
                or set(inputs[0]) & set(inputs[1]) or np.any(design.r[np.ix_(inputs[0], inputs[1])])):
            raise ValueError("mpc: the model or the weights couple the axes (the QP does not separate)")
        valve = (params.valve_min_voltage - params.valve_neutral_voltage,
                 params.valve_max_voltage - params.valve_neutral_voltage)
        self._axes = [_AxisQp(design, limits, *axis, valve) for axis in zip(axes, inputs, half, strict=True)]
        self._offsets = np.arange(int(limits.horizon) + 1) * design.period
        self._check_equilibrium()

    def _check_equilibrium(self) -> None:
        """A design that cannot even hold the ball still at the centre is refused."""
        zero = np.zeros(self.design.ad.shape[0])
        m = self.design.bd.shape[1]
        law_input = LawInput(zero, zero, np.zeros(m), np.zeros(m), self._hold(zero))
        # by OSQP, not the closed form; its time limit charged the factorisation
        out = self._command(law_input, closed_form=False, budget=SETUP_TIME_LIMIT)
        self.reset()
        if out.fell_back or not np.allclose(out.u, 0.0, atol=1e-3):
            raise ValueError(f"mpc: the QP does not solve at the equilibrium (u {out.u}, fell back {out.fell_back})")

    def _hold(self, x_ref: np.ndarray):
        def preview(offsets):
            return np.tile(x_ref, (len(offsets), 1)), np.zeros((len(offsets), self.design.bd.shape[1]))

        return preview

    def reset(self) -> None:
        for axis in self._axes:
            axis.reset()

    def command(self, law_input: LawInput) -> LawOutput:
        return self._command(law_input, closed_form=True, budget=self.limits.time_budget)

    def _command(self, law_input: LawInput, closed_form: bool, budget: float) -> LawOutput:
        """Each axis's closed form if it meets that axis's limits (and ``closed_form``), else its
        QP by OSQP within ``budget`` [s] for the period's solves; the fallback's command if a solve
        fails or runs out of time."""
        started = time.perf_counter()
        x_ref, u_ff = law_input.preview(self._offsets)
        u, iterations, active, solved = np.empty(len(law_input.applied)), 0, False, False
        for axis in self._axes:
            prepared = axis.prepare(law_input, x_ref, u_ff)
            u_axis = axis.closed_form(law_input, *prepared) if closed_form else None
            if u_axis is None:  # a second solve in the period gets what is left of the budget
                left = budget - (time.perf_counter() - started if solved else 0.0)
                u_axis, count, binds = axis.solve(law_input, *prepared, left)
                iterations, active, solved = iterations + count, active or binds, True
                if u_axis is None:
                    lqr = law_input.feedforward - self._fallback.gain @ (law_input.state - law_input.reference)
                    return LawOutput(lqr, time.perf_counter() - started, iterations, False, True)
            u[axis.inputs] = u_axis
        return LawOutput(u, time.perf_counter() - started, iterations, active, False)
