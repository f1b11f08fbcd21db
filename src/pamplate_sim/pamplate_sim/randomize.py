"""Domain randomisation: a seeded sampler of plants that differ from the design model (no ROS).

:func:`sample_plants` draws N plants: every plant.yaml parameter uniformly within
``spread`` of its nominal value (gravity and the valve's voltage range excepted: they
are known), every effect of :mod:`pamplate_sim.effects` within :data:`REALISTIC`, and
the transport delays. The result feeds the batch simulator directly (one PlantParams
per plant, one PlantEffects of (2, N) arrays) and, with N = 1, the simulator node
(``randomize_seed``). docs/model.md gives the source of each range.
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace

import numpy as np

from pamplate_sim.effects import PlantEffects
from pamplate_sim.plant import SPRINGS, VALVE_GAINS, PlantParams

#: Parameters not randomised: physical constants and the valve's electrical range.
# The muscles' springs too: the effects draw them (Tondu-Lopez from muscle_length and
# mean_pressure) in their place, and plant.yaml's are 0 (no ratio to draw around).
FIXED = ("gravity", "valve_neutral_voltage", "valve_min_voltage", "valve_max_voltage", *SPRINGS)

#: The plant.yaml parameters the sampler draws.
RANDOMISED = tuple(f.name for f in fields(PlantParams) if f.name not in FIXED)
#: Fields drawn with another's factor: the two springs and the two valve gains were one field
#: each when the benchmark's draws were documented, and so a seed still draws the plants
#: docs/control.md names (the two valves, of one type, drawn alike; the axes' loop gains still
#: differ, by their inertias).
_SHARED = {SPRINGS[1]: SPRINGS[0], VALVE_GAINS[1]: VALVE_GAINS[0]}
#: A factor is drawn for each plant.yaml field not _SHARED, the FIXED ones too.
_FACTORS = tuple(f.name for f in fields(PlantParams) if f.name not in _SHARED)

#: Ranges (low, high) of the effects, per axis and plant; docs/model.md says why.
REALISTIC: dict[str, tuple[float, float]] = {
    "level_offset": (-0.0175, 0.0175),  # [rad] +-1 deg
    "torque_offset": (-0.3, 0.3),  # [N m] a few % force mismatch of a pair
    "muscle_length": (0.18, 0.22),  # [m] DMSP-10-200 at its working length
    "mean_pressure": (1.0e5, 2.0e5),  # [Pa]
    "hysteresis": (0.0, 1.5e4),  # [Pa]
    "dead_band": (0.0, 0.1),  # [V]
    "gain_asymmetry": (-0.1, 0.1),  # [-]
    "max_pressure_rate": (4.0e6, 1.2e7),  # [Pa/s]
    "supply_drop": (0.0, 0.15),  # [-]
    "end_stop": (0.12, 0.15),  # [rad]
    "gyro_scale": (-0.03, 0.03),  # [-] MPU6050 sensitivity tolerance
    "touch_nonlinearity": (-0.02, 0.02),  # [-]
}
#: [s] ranges of the command delay and of its jitter, and of the sensor transport.
COMMAND_DELAY, COMMAND_JITTER, SENSOR_DELAY = (0.005, 0.02), (0.0, 0.002), (0.0, 0.005)


@dataclass(frozen=True)
class RandomPlants:
    seed: int
    params: list[PlantParams]  # one per plant
    effects: PlantEffects  # fields of shape (2, N)
    command_delay: np.ndarray  # (N,) [s]
    command_jitter: np.ndarray  # (N,) [s]
    sensor_delay: np.ndarray  # (N,) [s]

    def take(self, indices) -> RandomPlants:
        """Plants ``indices`` of these, in that order (the seed kept: it names the draw)."""
        i = np.asarray(indices, dtype=int)
        effects = replace(self.effects, **{name: getattr(self.effects, name)[:, i] for name in self.drawn_effects})
        return RandomPlants(self.seed, [self.params[k] for k in i], effects, self.command_delay[i],
                            self.command_jitter[i], self.sensor_delay[i])

    def describe(self, i: int, nominal: PlantParams, delays: bool = True) -> str:
        """One line naming plant ``i``: its seed and how it differs from ``nominal`` (and its delays)."""
        p = self.params[i]
        ratios = " ".join(f"{name}={_ratio(p, nominal, name):.3f}" for name in RANDOMISED)
        effects = " ".join(f"{name}=({self._pair(name, i)})" for name in self.drawn_effects)
        line = f"randomised plant {i} of seed {self.seed}: parameters x nominal: {ratios}; effects: {effects}"
        if delays:
            line += (
                f"; command delay {self.command_delay[i] * 1e3:.1f} ms (+{self.command_jitter[i] * 1e3:.1f} ms "
                f"jitter), sensor delay {self.sensor_delay[i] * 1e3:.1f} ms"
            )
        return line

    def differences(self, i: int, nominal: PlantParams) -> dict[str, str]:
        """What plant ``i`` draws unlike ``nominal``: ``plant.<name>`` -> "value (xratio)" for every
        randomised parameter, ``effects.<name>`` -> "x, y" for every effect drawn."""
        p = self.params[i]
        values = {f"plant.{name}": f"{getattr(p, name):.6g} (x{_ratio(p, nominal, name):.3f})" for name in RANDOMISED}
        values.update({f"effects.{name}": self._pair(name, i) for name in self.drawn_effects})
        return values

    def _pair(self, name: str, i: int) -> str:
        x, y = getattr(self.effects, name)[:, i]
        return f"{x:.4g}, {y:.4g}"

    @property
    def drawn_effects(self) -> tuple[str, ...]:
        """The effects the sampler drew (the others are at their PlantEffects default)."""
        return tuple(f.name for f in fields(PlantEffects) if np.ndim(getattr(self.effects, f.name)) == 2)


def sample_plants(
    nominal: PlantParams,
    n: int,
    seed: int,
    spread: float = 0.2,
    ranges: dict[str, tuple[float, float]] = REALISTIC,
) -> RandomPlants:
    """N plants around ``nominal`` (every parameter x U(1 - spread, 1 + spread)), seeded."""
    if n < 1 or not 0 <= spread < 1:
        raise ValueError(f"need n >= 1 and 0 <= spread < 1, got {n}, {spread}")
    unknown = sorted(set(ranges) - {f.name for f in fields(PlantEffects)})
    if unknown:
        raise ValueError(f"unknown effect(s): {', '.join(unknown)}")
    rng = np.random.default_rng(seed)
    params = []
    for _ in range(n):
        # a draw that gives a muscle unable to pull (braid angle too steep) is drawn again
        while True:
            factors = dict(zip(_FACTORS, rng.uniform(1 - spread, 1 + spread, len(_FACTORS)), strict=True))
            changes = {
                name: getattr(nominal, name) * factors[_SHARED.get(name, name)] for name in RANDOMISED
            }
            try:
                params.append(replace(nominal, **changes))
                break
            except ValueError:
                continue
    effects = PlantEffects(**{name: rng.uniform(low, high, (2, n)) for name, (low, high) in ranges.items()})
    return RandomPlants(
        seed=seed,
        params=params,
        effects=effects,
        command_delay=rng.uniform(*COMMAND_DELAY, n),
        command_jitter=rng.uniform(*COMMAND_JITTER, n),
        sensor_delay=rng.uniform(*SENSOR_DELAY, n),
    )


def _ratio(p: PlantParams, nominal: PlantParams, name: str) -> float:
    return getattr(p, name) / getattr(nominal, name)


#: Key of the seed in :attr:`SimulatedPlant.values` (the simulator node's parameter).
SEED_KEY = "randomize_seed"
#: The simulator's /diagnostics status that names its plant: "<node>: simulated plant".
PLANT_STATUS = "simulated plant"


@dataclass(frozen=True)
class SimulatedPlant:
    """The plant the simulator node runs, and how to name it (log line, /diagnostics values)."""

    params: PlantParams
    effects: PlantEffects | None
    name: str  # a few words
    summary: str  # one line, every value drawn
    values: dict[str, str]  # SEED_KEY, then what differs from the nominal plant (differences)


def simulator_plant(nominal: PlantParams, randomize_seed: int) -> SimulatedPlant:
    """``nominal`` itself for a seed of -1, else the plant drawn with that seed around it (one
    plant of :func:`sample_plants`; its delays are left to the caller: the node has none)."""
    if randomize_seed < 0:
        name = "the plant of plant.* (not randomised)"
        return SimulatedPlant(nominal, None, name, name, {SEED_KEY: str(randomize_seed)})
    drawn = sample_plants(nominal, 1, randomize_seed)
    summary = drawn.describe(0, nominal, delays=False) + " (randomize_seed; no transport delays)"
    return SimulatedPlant(drawn.params[0], drawn.effects, f"randomised plant of seed {randomize_seed}", summary,
                          {SEED_KEY: str(randomize_seed), **drawn.differences(0, nominal)})
