"""An identification input added to the control law's command (no ROS).

controller.yaml ``excitation.*``: with ``amplitude`` > 0 the law's valve command gets a
pseudo-random binary sequence (a maximum-length sequence, ``scipy.signal.max_len_seq``)
of +-``amplitude`` volts per axis, each bit held ``bit_period`` seconds, from ``start``
seconds after the loop went active (the estimator settled). With ``levels`` > 1 each bit's
amplitude is one of ``amplitude k / levels`` (k = 1 .. levels, drawn once per bit from a fixed
seed): a multi-level sequence (APRBS), whose range of amplitudes tells a valve's dead band
from its gain, which a binary one cannot (it opens the valve by one amplitude less the dead
band: gain and dead band trade, docs/identification.md). The x and y axes take the
sequence at two phases half its length apart, so they are uncorrelated. The feedback
stays closed around it, so the plate and the ball stay where the law holds them while
the input is rich enough to separate the valve lag, the delay and the loop gain
(docs/identification.md). The estimator is driven by the applied command, excitation
included, as by any command.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, replace

import numpy as np
import scipy.signal
from pamplate_runtime.config import documented

from pamplate_control.law import ControlLaw, LawInput, LawOutput
from pamplate_control.lqr import LqrDesign

#: Register length of the sequence: 2^10 - 1 bits (20 s at 20 ms a bit) before it repeats.
SEQUENCE_BITS = 10
#: Seed of the bits' amplitude levels (fixed: every run of a scenario excites alike).
LEVELS_SEED = 15


@dataclass(frozen=True)
class ExcitationConfig:
    """controller.yaml ``excitation.*`` (ranges: parameter_ranges.CONTROLLER)."""

    amplitude: float = documented("V", "PRBS added to the law's valve command, +- this; 0 = off")
    bit_period: float = documented("s", "how long each PRBS bit is held (a multiple of the control period)")
    start: float = documented("s", "from the loop going active (after the warm-up) to the first bit")
    levels: int = documented("-", "amplitude levels: each bit +- amplitude k / levels, k = 1 .. levels (1: binary)")

    def __post_init__(self) -> None:
        if self.levels < 1:
            raise ValueError(f"excitation.levels must be at least 1, got {self.levels}")


@functools.cache
def _sequence(levels: int) -> np.ndarray:
    """Each bit's signed amplitude over one period of the sequence, in units of ``amplitude``."""
    signs = scipy.signal.max_len_seq(SEQUENCE_BITS)[0] * 2.0 - 1.0
    return signs * np.random.default_rng(LEVELS_SEED).integers(1, levels + 1, len(signs)) / levels


def prbs(config: ExcitationConfig, t: np.ndarray) -> np.ndarray:
    """(len(t), 2) [V] the excitation at times t [s] from the loop going active."""
    t = np.asarray(t, dtype=float)
    sequence = _sequence(config.levels)
    bit = np.floor((t - config.start) / config.bit_period + 1e-9).astype(int)
    phases = np.stack([bit, bit + len(sequence) // 2], axis=-1) % len(sequence)
    return np.where((t >= config.start)[..., None], config.amplitude * sequence[phases], 0.0)


class ExcitedLaw:
    """A control law with :func:`prbs` added to its command; periods counted from its reset."""

    def __init__(self, law: ControlLaw, config: ExcitationConfig, period: float):
        self.law, self.config, self.period = law, config, period
        self._periods = 0

    @property
    def name(self) -> str:
        return self.law.name

    @property
    def design(self) -> LqrDesign:
        return self.law.design

    def command(self, law_input: LawInput) -> LawOutput:
        output = self.law.command(law_input)
        added = prbs(self.config, np.array([self._periods * self.period]))[0]
        self._periods += 1
        return replace(output, u=output.u + added)

    def reset(self) -> None:
        self._periods = 0
        self.law.reset()
