"""N nonlinear plants stepped at once (no ROS): parameter sweeps and controller tests.

Integrator: classical fixed-step RK4, vectorized over the N plants, with the valve
voltages held constant over each call of :meth:`BatchPlant.advance` (zero-order hold,
like the real valve command). The fastest modes of the model are the valve lag
(1/tau_v = 20 s^-1) and the open-loop poles near +-4 rad/s, so h = 1 ms (the
default) puts |lambda h| <= 0.02, and the largest step accepted, 5 ms, |lambda h| <=
0.1: deep inside RK4's stability region (|lambda h| < 2.78 on the real axis) with a
local error of order (lambda h)^5 / 120 (3e-11 and 1e-7). A fixed step
keeps the cost per simulated second constant and identical across the N plants;
``tests/test_batch.py`` checks it against scipy's solve_ivp at rtol 1e-10.

With :class:`pamplate_sim.effects.PlantEffects` the plants differ from the design model
(docs/model.md); the Bouc-Wen hysteresis adds two integrator rows, and the end stops
act after each step (the angle saturates, the rate reverses with the restitution):
``end_stop_steps`` counts, per axis and plant, the steps that ended at a stop, and
``touched_end_stop`` is true for a plant that ever met one.

A ball that leaves the plate (|x| > w/2 or |y| > l/2) is an event: ``left_plate``
latches, ``left_at`` holds the crossing time (interpolated within the step), and
that plant's state is frozen from then on, so no NaN or runaway values appear.

``ball=False`` simulates the plates without a ball (the plate-only identification
experiment, docs/identification.md): the ball's mass is 0, its states stay put.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from pamplate_sim.effects import EXTRA_STATES, PlantEffects, effect_terms, end_stops, valve_target
from pamplate_sim.plant import (
    STATE_SIZE,
    PlantParams,
    _constants,
    ball_on_plate,
    derivatives_axis_first,
    stack_params,
)

#: Largest integration step accepted [s] (see the module docstring).
MAX_STEP = 5e-3


class BatchPlant:
    """N plants (one parameter set shared, or one per plant) integrated together."""

    def __init__(
        self,
        params: PlantParams | Sequence[PlantParams],
        x0: np.ndarray,
        dt: float = 1e-3,
        effects: PlantEffects | None = None,
        ball: bool = True,
    ):
        x0 = np.array(x0, dtype=float)
        if x0.ndim != 2 or x0.shape[1] != STATE_SIZE:
            raise ValueError(f"x0 must have shape (N, {STATE_SIZE}), got {x0.shape}")
        if not np.all(np.isfinite(x0)):
            raise ValueError("x0 must be finite")
        if not (np.isfinite(dt) and 0 < dt <= MAX_STEP):
            raise ValueError(f"dt must be in (0, {MAX_STEP}] s, got {dt}")
        n = x0.shape[0]
        self.dt = float(dt)
        self.t = 0.0
        self.ball = bool(ball)
        extra = EXTRA_STATES if effects is not None and effects.has_hysteresis else 0
        self._s = np.zeros((STATE_SIZE + extra, n))  # (10 [+2], N): every state row contiguous
        self._s[:STATE_SIZE] = x0.T
        self.set_model(params, effects)
        self.end_stop_steps = np.zeros((2, n), dtype=np.int64)  # per axis (theta_x, theta_y) and plant
        self.left_plate = np.zeros(n, dtype=bool)
        self.left_at = np.full(n, np.nan)
        self._latch_off_plate(self._s, self._s, self.t, self.t)

    def set_model(self, params: PlantParams | Sequence[PlantParams], effects: PlantEffects | None = None) -> None:
        """New physics from now on, the state kept; the effects keep or lack the hysteresis as before."""
        n = self.n
        if not isinstance(params, PlantParams):
            if len(params) != n:
                raise ValueError(f"got {len(params)} parameter sets for {n} plants")
            params = stack_params(params)
        if params.size not in (None, n):
            raise ValueError(f"parameter arrays have {params.size} entries for {n} plants")
        extra = EXTRA_STATES if effects is not None and effects.has_hysteresis else 0
        if STATE_SIZE + extra != self._s.shape[0]:
            raise ValueError("the new effects add or drop the hysteresis states: make a new BatchPlant")
        self.params, self.effects = params, effects
        self._terms = None if effects is None else effect_terms(effects, params)
        if effects is not None and effects.has_end_stop:
            self._stops = (effects.axis("end_stop"), effects.axis("restitution"))
        else:
            self._stops = None

    @property
    def n(self) -> int:
        return self._s.shape[1]

    @property
    def touched_end_stop(self) -> np.ndarray:
        """(N,) bool: the plant met an end stop (either axis) since it was made."""
        return (self.end_stop_steps > 0).any(axis=0)

    @property
    def state(self) -> np.ndarray:
        """States (N, 10), a view: writing into it changes the plants."""
        return self._s[:STATE_SIZE].T

    @state.setter
    def state(self, value: np.ndarray) -> None:
        self._s[:STATE_SIZE] = np.asarray(value, dtype=float).T

    def set_state(self, state: np.ndarray, which: np.ndarray | slice | None = None) -> None:
        """Put plants ``which`` (all by default) in ``state`` and clear their left-plate event."""
        which = slice(None) if which is None else which
        state = np.asarray(state, dtype=float)
        if not np.all(np.isfinite(state)):
            raise ValueError("state must be finite")
        self.state[which] = state
        self.left_plate[which] = False
        self.left_at[which] = np.nan
        self._latch_off_plate(self._s, self._s, self.t, self.t)

    def state_derivative(self, u: np.ndarray) -> np.ndarray:
        """d(state)/dt (N, 10) at the current state under valve voltages u (N, 2) [V]."""
        rates = derivatives_axis_first(self._s, self._inputs(u), self.params, self._terms, ball=self.ball)
        rates = rates[:STATE_SIZE].T
        rates[self.left_plate] = 0.0
        return rates

    def advance(self, u: np.ndarray, duration: float) -> None:
        """Integrate ``duration`` seconds with the valve voltages u (N, 2) [V] held."""
        if not (np.isfinite(duration) and duration >= 0):
            raise ValueError(f"duration must be finite and >= 0, got {duration}")
        u_t = self._inputs(u)
        # the effects' valve target depends on u alone: once per call, not per RK4 stage
        target = None if self._terms is None else valve_target(u_t, _constants(self.params), self._terms)
        steps = int(np.floor(duration / self.dt + 1e-9))
        remainder = duration - steps * self.dt
        for _ in range(steps):
            self._step(u_t, self.dt, target)
        if remainder > 1e-12:
            self._step(u_t, remainder, target)

    def _inputs(self, u: np.ndarray) -> np.ndarray:
        u = np.asarray(u, dtype=float)
        if u.shape != (self.n, 2):
            raise ValueError(f"u must have shape ({self.n}, 2), got {u.shape}")
        if not np.all(np.isfinite(u)):
            raise ValueError("u must be finite (the valve voltages of every plant)")
        return np.ascontiguousarray(u.T)

    def _step(self, u_t: np.ndarray, h: float, target: np.ndarray | None) -> None:
        s, p, e, ball = self._s, self.params, self._terms, self.ball
        k1 = derivatives_axis_first(s, u_t, p, e, target, ball)
        k2 = derivatives_axis_first(s + (0.5 * h) * k1, u_t, p, e, target, ball)
        k3 = derivatives_axis_first(s + (0.5 * h) * k2, u_t, p, e, target, ball)
        k4 = derivatives_axis_first(s + h * k3, u_t, p, e, target, ball)
        k2 += k3
        k1 += k4
        k1 += 2.0 * k2
        new = s + (h / 6.0) * k1
        if self._stops is not None:
            at_stop = end_stops(new, *self._stops)
            if at_stop is not None:
                self.end_stop_steps += at_stop
        if self.left_plate.any():
            new[:, self.left_plate] = s[:, self.left_plate]
        self._latch_off_plate(s, new, self.t, self.t + h)
        self._s = new
        self.t += h

    def _latch_off_plate(self, before: np.ndarray, after: np.ndarray, t0: float, t1: float) -> None:
        """Latch plants whose ball is off the plate in ``after``; time the crossing linearly."""
        off = ~ball_on_plate(after.T, self.params) & ~self.left_plate
        if not off.any():
            return
        edges = (self.params.plate_width / 2, self.params.plate_length / 2)
        half = np.stack([np.broadcast_to(edge, (self.n,)) for edge in edges])[:, off]
        a, b = np.abs(before[0:4:2, off]), np.abs(after[0:4:2, off])
        # Fraction of the step at which each coordinate crosses its edge (1 if it does not).
        with np.errstate(divide="ignore", invalid="ignore"):
            fraction = np.where(b > half, np.clip((half - a) / (b - a), 0.0, 1.0), 1.0)
        self.left_plate[off] = True
        self.left_at[off] = t0 + (t1 - t0) * fraction.min(axis=0)


@dataclass(frozen=True)
class ClosedLoopResult:
    """Samples at the control instants: ``states[k]`` at ``t[k]``, ``inputs[k]`` applied from it."""

    t: np.ndarray  # (K,) [s]
    states: np.ndarray  # (K, N, 10)
    inputs: np.ndarray  # (K, N, 2) [V]
    left_plate: np.ndarray  # (N,) bool
    left_at: np.ndarray  # (N,) [s], NaN for plants that stayed on the plate


def run_closed_loop(
    params: PlantParams | Sequence[PlantParams],
    x0: np.ndarray,
    control_law: Callable[[float, np.ndarray], np.ndarray],
    duration: float,
    control_period: float,
    dt: float = 1e-3,
    effects: PlantEffects | None = None,
) -> ClosedLoopResult:
    """Run N plants under ``control_law(t, states (N, 10)) -> u (N, 2)`` [V], zero-order held.

    The law is called at t = 0, T, 2T, ... up to ``duration`` (inclusive), each with the
    true states at that instant; a sensor model or an estimator goes inside the law. The
    last input is recorded but not applied. Non-finite voltages raise ValueError.
    ``effects`` makes the plants differ from the design model (:mod:`pamplate_sim.effects`).
    """
    if not (np.isfinite(control_period) and control_period > 0):
        raise ValueError(f"control_period must be > 0 s, got {control_period}")
    if not (np.isfinite(duration) and duration >= 0):
        raise ValueError(f"duration must be >= 0 s, got {duration}")
    plant = BatchPlant(params, x0, dt, effects)
    count = int(np.floor(duration / control_period + 1e-9)) + 1
    t = np.arange(count) * control_period
    states = np.empty((count, plant.n, STATE_SIZE))
    inputs = np.empty((count, plant.n, 2))
    for k in range(count):
        states[k] = plant.state
        inputs[k] = control_law(float(t[k]), states[k].copy())
        if k + 1 < count:
            plant.advance(inputs[k], control_period)
    return ClosedLoopResult(t, states, inputs, plant.left_plate.copy(), plant.left_at.copy())
