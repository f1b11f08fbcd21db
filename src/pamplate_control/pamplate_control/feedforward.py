"""Reference state and feedforward input for a ball trajectory, from the linear model.

The ball position is not quite a flat output of the exact linear model: the plate's
angular acceleration also pushes the ball (the ``m_b r`` coupling of the mass
matrix), which puts two zeros, near +-sqrt(g / r) ~ +-27 rad/s, in the transfer
function from valve to ball. The reference state and input are therefore taken from
the model's own transfer functions, expanded in powers of s at s = 0:

    x_ref(s) = (sI - A)^-1 B U(s),  U(s) = p(s) / (C (sI - A)^-1 B)

so x_ref = sum_k X_k p^(k) and u_ff = sum_k U_k p^(k), with p^(k) the k-th time
derivative of the ball reference. The series converges for frequencies below the
zeros; truncated at the snap (k = 4, what :class:`pamplate_msgs.msg.Reference`
carries) it satisfies x_ref' = A x_ref + B u_ff exactly whenever the fifth
derivative is zero, and with an error of X_5 p^(5) otherwise (about 1e-4 of the
feedforward for a 10 s circle).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

#: Highest derivative of the ball reference used (snap).
ORDER = 4
#: State index of the ball position along x and y.
POSITION_STATES = (0, 2)


@dataclass(frozen=True)
class Feedforward:
    state_gain: np.ndarray  # (ORDER+1, 10, 2): x_ref = sum_k state_gain[k] @ p^(k)
    input_gain: np.ndarray  # (ORDER+1, 2, 2): u_ff = sum_k input_gain[k] @ p^(k)

    @cached_property
    def _gain(self) -> np.ndarray:
        """((ORDER+1) * 2, 12): flattened derivatives to (x_ref, u_ff), one product per call
        (two einsums took most of the MPC's preview of 31 instants)."""
        gain = np.concatenate([self.state_gain, self.input_gain], axis=1)
        return gain.transpose(0, 2, 1).reshape(-1, gain.shape[1])

    def reference(self, derivatives: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(x_ref (..., 10), u_ff (..., 2) [V off neutral]) for ``derivatives`` (..., ORDER+1, 2)."""
        d = np.asarray(derivatives, dtype=float)
        both = d.reshape(*d.shape[:-2], -1) @ self._gain
        n = self.state_gain.shape[1]
        return both[..., :n], both[..., n:]


def _reciprocal_series(n: np.ndarray) -> np.ndarray:
    """Coefficients h of 1 / sum_k n_k s^k, as many as n has (n_0 != 0)."""
    h = np.zeros_like(n)
    h[0] = 1.0 / n[0]
    for k in range(1, n.size):
        h[k] = -np.dot(n[1 : k + 1], h[k - 1 :: -1][:k]) / n[0]
    return h


def feedforward_from_model(a: np.ndarray, b: np.ndarray, order: int = ORDER) -> Feedforward:
    """Series coefficients for the two inputs, each driving its own ball axis."""
    n = a.shape[0]
    inputs = b.shape[1]
    try:
        a_inv = np.linalg.inv(a)
    except np.linalg.LinAlgError:
        raise ValueError("the model has a pole at s = 0 (e.g. the paper's Eq. 22): no series about s = 0") from None
    state_gain = np.zeros((order + 1, n, inputs))
    input_gain = np.zeros((order + 1, inputs, inputs))
    for j, i_pos in enumerate(POSITION_STATES):
        # (sI - A)^-1 b_j = -sum_k s^k A^-(k+1) b_j
        m = np.empty((order + 1, n))
        power = -a_inv @ b[:, j]
        for k in range(order + 1):
            m[k] = power
            power = a_inv @ power
        dc = m[:, i_pos]
        if abs(dc[0]) < 1e-12 * np.abs(m[0]).max():
            raise ValueError(f"input {j} has no static gain to ball state {i_pos}: no feedforward")
        h = _reciprocal_series(dc)
        for k in range(order + 1):
            input_gain[k, j, j] = h[k]
            state_gain[k, :, j] = sum(m[i] * h[k - i] for i in range(k + 1))
    return Feedforward(state_gain, input_gain)
