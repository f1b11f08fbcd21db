"""The controller's settings, from flat ROS-style parameters, and the loop they build.

No ROS here: the node hands in ``{"bryson.position": 0.05, ...}`` (its declared
parameters), the tests and the benchmark read the same keys from
``config/controller.yaml``. Every error is a ValueError naming the parameter.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from pamplate_runtime.config import NODE_PARAMETERS, from_mapping
from pamplate_runtime.params_files import flatten, node_key
from pamplate_sim.plant import STATE_SIZE, PlantParams, level_offset_columns, linear_model

from pamplate_control import parameter_ranges
from pamplate_control.control_loop import ControlLoop, LoopDelays
from pamplate_control.estimator import (
    MAX_SAMPLE_AGE,
    TABLE_SIZE,
    TIME_QUANTUM,
    DisturbanceConfig,
    EstimatorConfig,
    KalmanEstimator,
)
from pamplate_control.excitation import ExcitationConfig, ExcitedLaw
from pamplate_control.failsafe import FailsafeConfig
from pamplate_control.feedforward import feedforward_from_model
from pamplate_control.law import ControlLaw, LqrLaw
from pamplate_control.lqr import (
    INPUT_SIZE,
    BrysonLimits,
    LqrDesign,
    bryson_weights,
    design_lqr,
    design_plate_lqr,
    validate_weights,
    weight_matrix,
)
from pamplate_control.mpc import MpcLaw, MpcLimits
from pamplate_control.valve_compensation import ValveCompensation

#: Parameter groups made of one dataclass each: prefix -> class (field: prefix with "_" for ".").
GROUPS = {
    "bryson": BrysonLimits,
    "estimator": EstimatorConfig,
    "failsafe": FailsafeConfig,
    "delay": LoopDelays,
    "valve": ValveCompensation,
    "disturbance": DisturbanceConfig,
    "mpc": MpcLimits,
    "mpc.bryson": BrysonLimits,
    "excitation": ExcitationConfig,
}
#: The control laws (parameter ``law``).
LAWS = ("lqr", "mpc")
#: What the loop holds (parameter ``mode``): the ball, or the plate alone (no ball on it).
MODES = ("ball", "plate")

#: The other parameters: name -> (unit, description).
SCALARS = {
    "rate": ("Hz", "control loop rate; the gains are designed for this period"),
    "feedforward": ("-", "add the reference state and input from the trajectory's derivatives"),
    "law": ("-", "control law: lqr (gains from bryson.* or lqr.*) or mpc (mpc.*, its weights mpc.bryson.*)"),
    "mode": ("-", "ball: balance the ball; plate: no ball, hold the plate level from the IMU alone (LQR on the "
             "plate's states, no touch needed: the plate-only identification experiment)"),
}
#: Optional explicit weights (absent: Bryson's rule): name -> (size, description).
WEIGHTS = {
    "lqr.q": (STATE_SIZE, "explicit LQR state weight Q: 10 diagonal or 100 row-major values (overrides bryson.*)"),
    "lqr.r": (
        INPUT_SIZE,
        "explicit LQR input weight R [1/V^2]: 2 diagonal or 4 row-major values (overrides bryson.voltage)",
    ),
}


def describe(name: str) -> tuple[str, str]:
    """(unit, description) of parameter ``name``."""
    group, _, key = name.rpartition(".")
    if group in GROUPS:
        meta = {f.name: f.metadata for f in fields(GROUPS[group])}[key]
        return meta["unit"], meta["description"]
    if name in SCALARS:
        return SCALARS[name]
    return "-", WEIGHTS[name][1]


@dataclass(frozen=True)
class ControllerConfig:
    rate: float
    feedforward: bool
    law: str
    mode: str
    bryson: BrysonLimits
    estimator: EstimatorConfig
    failsafe: FailsafeConfig
    delay: LoopDelays
    valve: ValveCompensation
    disturbance: DisturbanceConfig
    mpc: MpcLimits
    mpc_bryson: BrysonLimits
    excitation: ExcitationConfig
    q: np.ndarray | None = None  # explicit weights, None: Bryson's rule
    r: np.ndarray | None = None

    @property
    def period(self) -> float:
        return 1.0 / self.rate

    def weights(self) -> tuple[np.ndarray, np.ndarray]:
        q, r = bryson_weights(self.bryson)
        return (q if self.q is None else self.q), (r if self.r is None else self.r)

    @classmethod
    def from_parameters(cls, values: Mapping[str, Any]) -> ControllerConfig:
        """From flat ``group.name`` keys; ``lqr.q`` / ``lqr.r`` may be missing."""
        known = {f"{g}.{f.name}" for g, c in GROUPS.items() for f in fields(c)} | set(SCALARS) | set(WEIGHTS)
        unknown = sorted(set(values) - known)
        if unknown:
            raise ValueError(f"unknown controller parameter(s): {', '.join(unknown)}")
        missing = sorted(known - set(WEIGHTS) - set(values))
        if missing:
            raise ValueError(f"missing controller parameter(s): {', '.join(missing)}")
        parameter_ranges.check(parameter_ranges.CONTROLLER, values, describe)
        rate = values["rate"]
        if isinstance(rate, bool) or not isinstance(rate, (int, float)) or not (math.isfinite(rate) and rate > 0):
            raise ValueError(f"rate must be a positive number of Hz, got {rate!r}")
        if not isinstance(values["feedforward"], bool):
            raise ValueError(f"feedforward must be true or false, got {values['feedforward']!r}")
        if values["law"] not in LAWS:
            raise ValueError(f"law must be one of {', '.join(LAWS)}, got {values['law']!r}")
        if values["mode"] not in MODES:
            raise ValueError(f"mode must be one of {', '.join(MODES)}, got {values['mode']!r}")
        if values["mode"] == "plate" and values["law"] != "lqr":
            raise ValueError(f"mode plate holds the plate with the LQR: law must be lqr, got {values['law']!r}")
        groups = {}
        for prefix, group_cls in GROUPS.items():
            items = {f.name: values[f"{prefix}.{f.name}"] for f in fields(group_cls)}
            try:
                groups[prefix.replace(".", "_")] = from_mapping(group_cls, prefix, items)
            except ValueError as error:
                raise (error if str(error).startswith(f"{prefix}.") else ValueError(f"{prefix}: {error}")) from None
        explicit = {}
        for name, (size, _) in WEIGHTS.items():
            given = values.get(name)
            try:  # missing or [] (the declared "not given"): Bryson's rule
                explicit[name] = None if given is None or given == [] else weight_matrix(given, size, name)
            except (TypeError, ValueError) as error:
                raise ValueError(f"{name}: {error}") from None
        law = values["law"]
        config = cls(float(rate), values["feedforward"], law, values["mode"], q=explicit["lqr.q"], r=explicit["lqr.r"],
                     **groups)
        check_sample_ages(config)
        return config


def check_sample_ages(config: ControllerConfig) -> None:
    """The oldest sample the fail-safe accepts (its timeout, plus the IMU's lag) must be
    within the estimator's precomputed tables (:data:`MAX_SAMPLE_AGE`): each 0.1 ms more
    costs about 0.5 ms of start-up CPU, and past the tables an expm per control period."""
    f, delay = config.failsafe, config.estimator.imu_delay
    for name in ("touchscreen_timeout", "imu_timeout"):
        age = getattr(f, name) + delay
        if age > MAX_SAMPLE_AGE:
            raise ValueError(
                f"failsafe.{name} + estimator.imu_delay = {age:g} s must be at most {MAX_SAMPLE_AGE:g} s: "
                f"the estimator precomputes every sample age up to it ({TABLE_SIZE} steps of {TIME_QUANTUM:g} s)"
            )


def read_parameters(path: str | Path, node: str) -> dict[str, Any]:
    """Flat parameters of ``node``'s section (``/**/<node>: ros__parameters:``) of a ROS parameters file."""
    with open(path) as stream:
        document = yaml.safe_load(stream)
    try:
        return flatten(document[node_key(node)]["ros__parameters"])
    except (KeyError, TypeError, AttributeError):
        raise ValueError(f"{path}: expected '{node_key(node)}: ros__parameters:'") from None


def read_controller_parameters(path: str | Path) -> dict[str, Any]:
    """The control law's flat parameters in a controller YAML (the node's own left out)."""
    return {k: v for k, v in read_parameters(path, "controller").items() if k not in NODE_PARAMETERS}


def load_controller_config(path: str | Path) -> ControllerConfig:
    try:
        return ControllerConfig.from_parameters(read_controller_parameters(path))
    except ValueError as error:
        raise ValueError(f"{path}: {error}") from None


def design(params: PlantParams, config: ControllerConfig) -> LqrDesign:
    """The LQR of ``config``; a ValueError names the parameters that caused a failure."""
    q, r = config.weights()
    q_name = "lqr.q" if config.q is not None else "bryson.position/velocity/angle/angular_rate/pressure_difference"
    r_name = "lqr.r" if config.r is not None else "bryson.voltage"
    try:
        validate_weights(q, r)
    except ValueError as error:
        raise ValueError(f"{q_name if str(error).startswith('Q') else r_name}: {error}") from None
    try:
        return (design_plate_lqr if config.mode == "plate" else design_lqr)(params, config.period, q, r)
    except ValueError as error:
        cause = "plant.*" if "stabilizable" in str(error) else f"{q_name}, {r_name}, rate and plant.*"
        raise ValueError(f"no LQR design ({cause}): {error}") from None


def build_law(params: PlantParams, config: ControllerConfig) -> ControlLaw:
    """The control law of ``config`` on ``params`` (with the identification input of
    ``excitation.*`` if its amplitude is not 0); ValueError naming the parameter if none."""
    if config.law == "lqr":
        law = LqrLaw(design(params, config))
    else:
        try:
            terminal = design_lqr(params, config.period, *bryson_weights(config.mpc_bryson))
        except ValueError as error:
            raise ValueError(f"mpc.bryson.*: {error}") from None
        law = MpcLaw(terminal, params, config.mpc, fallback=design(params, config))
    return ExcitedLaw(law, config.excitation, config.period) if config.excitation.amplitude > 0 else law


def build_loop(params: PlantParams, config: ControllerConfig) -> ControlLoop:
    """The whole controller: control law, Kalman filter, feedforward and fail-safe.

    ``mode: plate`` (no ball): the filter runs on the law's plate model (the ball states
    decoupled, still at 0) without the disturbances (the level offset acts on the ball
    alone); the set-points are checked on the model with the ball, and not followed."""
    law = build_law(params, config)
    lqr = law.design
    f = config.failsafe
    plate = config.mode == "plate"
    max_age = max(f.touchscreen_timeout, f.imu_timeout) + config.estimator.imu_delay + config.delay.sensor
    estimator = KalmanEstimator(
        lqr.a, lqr.b, config.estimator, params.gravity, max_age,
        None if plate else config.disturbance, level_offset_columns(params), ball=not plate,
    )
    try:
        estimator.steady_state(config.period, tuple(estimator.rows))
    except (ValueError, np.linalg.LinAlgError) as error:
        raise ValueError(f"estimator.*: no stationary Kalman filter for this noise model: {error}") from None
    feedforward = feedforward_from_model(*(linear_model(params) if plate else (lqr.a, lqr.b)))
    return ControlLoop(
        params, law, estimator, feedforward, f, config.feedforward, config.delay, config.valve, plate_only=plate
    )
