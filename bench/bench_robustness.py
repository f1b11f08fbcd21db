#!/usr/bin/env python3
"""Robustness benchmark: the controller designed on nominal parameters against randomised plants.

Run from the workspace with the environment set up (``source scripts/env.sh``):

    python bench/bench_robustness.py                 # 200 plants (long: about 1 s per plant-second)
    python bench/bench_robustness.py --plants 8      # a quick look
    python bench/bench_robustness.py --no-effects    # parameters only (every one within +-20 %)
    python bench/bench_robustness.py --design-params identified.yaml   # designed on an overlay
    python bench/bench_robustness.py --controller old_controller.yaml  # another controller.yaml
    python bench/bench_robustness.py --design-delay own   # each plant's controller told its delay
    python bench/bench_robustness.py --identified         # each plant's controller designed on what
                                                          # a plate-only experiment on it identified
    python bench/bench_robustness.py --identified --identify-valve   # and its valve dead band and
                                                          # muscle hysteresis identified and compensated
    python bench/bench_robustness.py --true-designs       # each plant's controller designed on its
                                                          # true parameters, delay and valve.*
    python bench/bench_robustness.py --only 56,178 ...    # those plants of the 200 only

Each plant (pamplate_sim.randomize.sample_plants: every plant.yaml parameter within
+-20 %, every effect of pamplate_sim.effects at its realistic level, 5-20 ms command
delay with jitter, 0-5 ms sensor transport) runs the whole controller (run_rig:
sensors, estimator, law) twice: from 10 cm off centre, and on the 10 cm, 10 s circle
(smaller on a plate too short for it: :func:`circles`).
The plants are drawn around the nominal plant.yaml; the controller (``--controller``,
default config/controller.yaml) is designed on the nominal plant.yaml, or on it with the
``plant:`` values of ``--design-params`` (a plant.yaml-format overlay, e.g. identified
parameters) in their place, with ``--design-delay`` as its command delay (``own``: each
plant's controller designed for that plant's mean command delay, as the identification
of issue 15 part 2 estimates it, within 2 ms) and
``--design-dead-band`` and ``--design-hysteresis`` as the valves' dead band and the
muscles' hysteresis it compensates. ``--identified`` runs the plate-only identification
experiment of config/experiments.yaml (no ball, PRBS under the plate-angle loop, the same
effects and delays) on every plant first, and designs each plant's controller on the
valve gain, valve lag, muscle stiffness and command delay identified on it
(pamplate_control.identification, as the ``identify`` tool would from its bags); with
``--identify-valve`` also on the dead band and hysteresis identified on it (``identify
--dead-band --hysteresis``, from the 4-level PRBS of identify_plate_valve: its controller
compensates those, not the fixed ones). ``--true-designs`` designs each plant's controller on
what the plant is (:func:`true_designs`): what an identification is measured against.
``--only`` runs some plants of the ``--plants`` draw (named by their index in it; their
noise differs from the whole draw's run, as the batch draws it for the plants it holds). Targets
(issue 15): 100 % stabilised, worst settling <= 2.0 s, worst circle RMS <= 3 mm,
steady-state error <= 0.5 mm. Tables are printed in Markdown, with the wall and CPU time.
"""

from __future__ import annotations

import argparse
import functools
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from identification_runs import EXCITATION, excited_runs  # noqa: E402
from pamplate_bringup.scenario import load_scenarios  # noqa: E402
from pamplate_control.closed_loop import Delay, run_rig  # noqa: E402
from pamplate_control.config import load_controller_config  # noqa: E402
from pamplate_control.control_loop import LoopDelays  # noqa: E402
from pamplate_control.excitation import ExcitationConfig  # noqa: E402
from pamplate_control.failsafe import ReferenceLimits  # noqa: E402
from pamplate_control.identification import (  # noqa: E402
    LINEAR,
    ValveModel,
    combine,
    compensated,
    identify,
    loop_gains,
    plant_overlay,
)
from pamplate_control.trajectories import Circle  # noqa: E402
from pamplate_sim.effects import effect_terms  # noqa: E402
from pamplate_sim.plant import PlantParams, load_plant_params  # noqa: E402
from pamplate_sim.randomize import REALISTIC, sample_plants  # noqa: E402
from pamplate_sim.sensors import load_sensor_configs  # noqa: E402

PARAMS = load_plant_params(ROOT / "config" / "plant.yaml")
TOUCH, IMU = load_sensor_configs(ROOT / "config" / "simulator.yaml")
#: [s] the run from 10 cm lasts four times the settling target, so that its last second (the
#: steady state) is past the transient: over 3-4 s the identified designs were still closing in
#: (median 1.2 mm, 0.25 mm over 7-8 s: docs/control.md). EARLY is that earlier window, kept as a row.
SETTLE_SECONDS, CIRCLE_SECONDS, CIRCLE_FROM = 8.0, 10.0, 4.0
EARLY = (3.0, 4.0)
BAND = 0.005  # [m] settled: within 5 mm from then on
STABLE = 0.02  # [m] stabilised: on the plate and within 2 cm over the last second
#: [Pa] hysteresis compensated for plants drawing 0-15 kPa: too much is a relay that pushes
#: the way the pressure moves; the middle (7.5 kPa) lost a plant of 1.4 kPa that 4 kPa kept
#: (20 plants, docs/control.md).
BENCH_HYSTERESIS = 4.0e3
#: [m], [s] the circle tracked, where the plate takes it (:func:`circles`).
CIRCLE_RADIUS, CIRCLE_PERIOD = 0.1, 10.0
#: [s] the command delay designed for by default: the middle of the plants' 5-20 ms.
DESIGN_DELAY = 0.0125
#: ``--design-delay`` for a controller per plant, designed for that plant's own delay.
OWN = "own"


def bench_config(path: Path, design_delay: float, dead_band: float | None, hysteresis: float | None = None):
    """The controller of ``path`` told what the benchmark's plants are assumed to be: the command
    delay it designs for, the valve dead band and the muscles' hysteresis it compensates (None:
    that of ``path``)."""
    config = load_controller_config(path)
    valve = config.valve
    return replace(config, delay=LoopDelays(design_delay, 0.0),
                   valve=replace(valve, dead_band=valve.dead_band if dead_band is None else (dead_band,) * 2,
                                 hysteresis=valve.hysteresis if hysteresis is None else (hysteresis,) * 2))


def mean_delays(plants) -> np.ndarray:
    """[s] each plant's mean command delay (its delay and half its uniform jitter)."""
    return plants.command_delay + plants.command_jitter / 2


def per_plant(config, delays: np.ndarray) -> list:
    """One controller per plant, ``config`` designed for that plant's command delay [s]."""
    return [replace(config, delay=LoopDelays(float(d), 0.0)) for d in delays]


def true_designs(plants, config) -> tuple[list[PlantParams], list]:
    """Each plant's design and controller on what it is: its plant.yaml values, the springs its
    muscles' Tondu-Lopez model gives (``muscle_stiffness_x``, ``_y``), its mean command delay,
    and its valves' dead band and its muscles' hysteresis compensated as drawn (``config`` with those in its place)."""
    e, n = plants.effects, len(plants.params)
    width = np.broadcast_to(e.axis("hysteresis_width"), (2, n))
    designs, configs = [], []
    for i, (params, c) in enumerate(zip(plants.params, per_plant(config, mean_delays(plants)), strict=True)):
        designs.append(params.with_springs(*map(float, effect_terms(plants.take([i]).effects, params).stiffness[:, 0])))
        configs.append(replace(c, valve=replace(c.valve, dead_band=tuple(map(float, e.dead_band[:, i])),
                                                hysteresis=tuple(map(float, e.hysteresis[:, i])),
                                                hysteresis_width=tuple(map(float, width[:, i])))))
    return designs, configs


def scenario_excitation(name: str) -> ExcitationConfig:
    """The PRBS of config/experiments.yaml's scenario ``name`` (its amplitude, bit period and levels)."""
    scenario = load_scenarios(ROOT / "config" / "experiments.yaml")[name]
    controller = scenario.parameters["controller"]
    return replace(EXCITATION, amplitude=controller["excitation.amplitude"],
                   bit_period=controller["excitation.bit_period"],
                   levels=controller.get("excitation.levels", EXCITATION.levels))


def identified(plants, effects: bool, design: PlantParams, duration: float, fallback_delay: float,
               valve_model: ValveModel = LINEAR, jobs: int = 1,
               names=None) -> tuple[list[PlantParams], np.ndarray, list[dict]]:
    """Each plant's design, command delay [s] and identified valve.* (Overlay.valve: with
    ``valve_model``, the dead band and hysteresis), from a plate-only experiment on it
    (``duration`` s, from 1 s on; the PRBS of identify_plate, or of identify_plate_valve with the
    dead band and hysteresis; repeated at half of it where the plate left the fits' linear range
    or the gyro clipped, as ``identify`` advises), the controller designed on ``design`` holding
    the plate, the fits in ``jobs`` processes. A plant whose identification gives no overlay
    keeps ``design`` and ``fallback_delay`` [s]. ``names``: the plants' indices in the tables."""
    names = list(range(len(plants.params))) if names is None else names
    excitation = scenario_excitation("identify_plate" if valve_model == LINEAR else "identify_plate_valve")
    fit = functools.partial(identify, start=1.0, gyro_cutoff=IMU.lowpass_cutoff, valve_model=valve_model,
                            gyro_range=IMU.gyro_full_scale)

    def experiments(which, excitation):
        recorded = excited_runs(which.params, which.effects if effects else None,
                                Delay(which.command_delay, which.command_jitter), duration, which.seed, design,
                                excitation, ball=False, imu_config=IMU)
        with ProcessPoolExecutor(jobs) as pool:
            return list(pool.map(fit, [r.recording for r in recorded]))

    fits = experiments(plants, excitation)
    # as identify's warning tells a user: the plate left the linear range or the gyro clipped,
    # repeat with half the PRBS
    again = [i for i, axes in enumerate(fits) if any(a.excitation_too_large for a in axes.values())]
    if again:
        print(f"\nplants {', '.join(str(names[i]) for i in again)}: the plate left the linear range or the gyro "
              f"clipped under the {excitation.amplitude:g} V PRBS; repeated with {excitation.amplitude / 2:g} V")
        halved = replace(excitation, amplitude=excitation.amplitude / 2)
        for i, axes in zip(again, experiments(plants.take(again), halved), strict=True):
            fits[i] = axes
    designs, delays, valves, true_delays = [], [], [], mean_delays(plants)
    errors = {"gain": [], "delay": [], "dead_band": [], "hysteresis": []}  # identified against true, per axis
    print("\n| plant | loop gain x, y: identified / plant.yaml values | delay: identified / true [ms] | "
          "valve.* identified (true x, y) | warning |")
    print("| --- | --- | --- | --- | --- |")
    for i, axes in enumerate(fits):
        warnings = [w for axis in axes.values() for w in axis.warnings]
        try:
            overlay = plant_overlay(combine([axes]), PARAMS)
        except ValueError as refused:
            designs.append(design)
            delays.append(fallback_delay)
            valves.append({})
            print(f"| {names[i]} | - | - / {true_delays[i] * 1e3:.1f} | - | {refused}: designed as without "
                  "--identified |")
            continue
        designs.append(overlay.params)
        delays.append(overlay.command_delay.value)
        valves.append(overlay.valve)
        ratio = loop_gains(overlay.params) / loop_gains(plants.params[i])
        truth = (f"dead band {plants.effects.dead_band[0, i]:.3f}, {plants.effects.dead_band[1, i]:.3f} V, "
                 f"hysteresis {plants.effects.hysteresis[0, i]:.0f}, {plants.effects.hysteresis[1, i]:.0f} Pa"
                 if effects else "none")
        found = ", ".join(f"{name} {pair[0].value:.4g}, {pair[1].value:.4g}" for name, pair in overlay.valve.items())
        print(f"| {names[i]} | {ratio[0]:.3f}, {ratio[1]:.3f} | {delays[-1] * 1e3:.1f} / {true_delays[i] * 1e3:.1f} | "
              f"{found or '-'} ({truth}) | {'; '.join(warnings)} |", flush=True)
        errors["gain"] += list(ratio)
        errors["delay"].append(delays[-1] - true_delays[i])
        if effects and overlay.valve:
            errors["dead_band"] += [e.value - plants.effects.dead_band[a, i] for a, e in
                                    enumerate(overlay.valve["dead_band"])]
            errors["hysteresis"] += [(e.value, plants.effects.hysteresis[a, i]) for a, e in
                                     enumerate(overlay.valve["hysteresis"])]
    identification_summary(errors)
    return designs, np.array(delays), valves


def identification_summary(errors: dict[str, list]) -> None:
    """What the identification found against the plants' true values, over the plants not refused."""
    gain, delay = np.array(errors["gain"]), np.array(errors["delay"]) * 1e3
    if not len(gain):
        return
    print(f"\nIdentified against true: loop gain median {np.median(gain):.3f}, {gain.min():.2f}-{gain.max():.2f}, "
          f"{np.sum(abs(gain - 1) <= 0.2)} of {len(gain)} axes within 20 %; command delay median "
          f"{np.median(delay):+.1f} ms, {delay.min():+.1f} to {delay.max():+.1f} ms, "
          f"{np.sum(abs(delay) <= 2)} of {len(delay)} within 2 ms")
    if errors["dead_band"]:
        band = np.array(errors["dead_band"])
        found = np.array([h for h, _ in errors["hysteresis"]])
        true = np.array([t for _, t in errors["hysteresis"]])
        ratio = found[found > 0] / true[found > 0]
        elsewhere = (f", elsewhere median {np.median(ratio):.2f} of the true, {ratio.min():.2f}-{ratio.max():.2f}"
                     if len(ratio) else "")
        print(f"dead band median {np.median(band) * 1e3:+.1f} mV, {band.min():+.3f} to {band.max():+.3f} V, "
              f"{np.sum(abs(band) <= 0.01)} of {len(band)} axes within 0.01 V; hysteresis 0 on "
              f"{np.sum(found == 0)} axes (true up to {true[found == 0].max(initial=0):.0f} Pa there){elsewhere}")


def circles(designs: list[PlantParams], config) -> list[Circle]:
    """The circle each plant's controller is asked to track: CIRCLE_RADIUS, or the largest its
    design's plate takes. The controller refuses a set-point within
    ``failsafe.reference_edge_margin`` of the edge of the plate it is designed on (and carries
    the last one it took, then holds it still), so a circle beyond that measured the refusal,
    not the tracking: designed on their true plates, the five shortest of the 200 (plate_length
    0.234-0.236 m, where 0.24 m takes the 10 cm circle) were the five worst circles, 16-22 mm
    (docs/control.md). The reference node's feasibility check (its stricter
    ``limits.edge_margin``) would not publish such a circle at all."""
    configs = config if isinstance(config, list) else [config] * len(designs)
    tracks = []
    for params, c in zip(designs, configs, strict=True):
        limits = ReferenceLimits.of(params, c.failsafe)
        fits = min(limits.half_width, limits.half_length)
        tracks.append(Circle(0.0, 0.0, min(CIRCLE_RADIUS, fits), CIRCLE_PERIOD))
    return tracks


def cpu_seconds() -> float:
    """CPU time of this process and of its finished children (the identification's fits)."""
    t = os.times()
    return t.user + t.system + t.children_user + t.children_system


def indices(text: str) -> list[int]:
    return [int(i) for i in text.split(",")]


def design_delay(text: str) -> float | str:
    return text if text == OWN else float(text)


def error(run) -> np.ndarray:
    return np.hypot(*np.moveaxis(run.states[:, :, [0, 2]] - run.references, -1, 0))


def design_params(overlay: Path | None) -> PlantParams:
    """The nominal plant.yaml with the ``plant:`` values of ``overlay`` (same format) in their place."""
    if overlay is None:
        return PARAMS
    document = yaml.safe_load(overlay.read_text())
    try:
        values = document["/**"]["ros__parameters"]["plant"]
    except (KeyError, TypeError):
        raise SystemExit(f"{overlay}: expected '/**: ros__parameters: plant:' with plant parameters") from None
    try:
        return PlantParams.from_mapping({**asdict(PARAMS), **values})
    except ValueError as error:
        raise SystemExit(f"{overlay}: {error}") from None


def run_plants(plants, effects: bool, config, start: np.ndarray, duration: float, trajectory=None, design=PARAMS,
               designs=None):
    """``start``: the state all plants start in (10,), or each its own (n, 10)."""
    n = len(plants.params)
    return run_rig(
        design,
        config,
        TOUCH,
        IMU,
        np.broadcast_to(start, (n, start.shape[-1])).copy(),
        duration,
        trajectory,
        seed=plants.seed,
        plant_params=plants.params,
        effects=plants.effects if effects else None,
        command_delay=Delay(plants.command_delay, plants.command_jitter),
        sensor_delay=Delay(plants.sensor_delay),
        designs=designs,
    )


def measure(plants, effects: bool, config, design: PlantParams, designs=None) -> dict[str, np.ndarray]:
    start = np.zeros(10)
    start[0] = 0.1
    settle = run_plants(plants, effects, config, start, SETTLE_SECONDS, design=design, designs=designs)
    e = error(settle)
    outside = e > BAND
    last_out = np.array([settle.t[np.flatnonzero(col)[-1]] if col.any() else 0.0 for col in outside.T])
    late = settle.t >= SETTLE_SECONDS - 1.0
    early = (settle.t >= EARLY[0]) & (settle.t < EARLY[1])
    tracks = circles([design] * len(plants.params) if designs is None else designs, config)
    on_circle = np.zeros((len(tracks), 10))
    for state, circle in zip(on_circle, tracks, strict=True):
        state[[0, 2]], state[[1, 3]] = circle.sample(0.0)[:2]
    tracked = run_plants(plants, effects, config, on_circle, CIRCLE_SECONDS, tracks, design, designs)
    ec = error(tracked)[tracked.t >= CIRCLE_FROM]
    stable = ~settle.left_plate & ~tracked.left_plate & (e[late].max(axis=0) < STABLE)
    return {
        "stable": stable,
        "settling": np.where(stable, last_out, np.inf),
        "circle": np.where(stable, np.sqrt(np.mean(ec**2, axis=0)), np.inf),
        "steady": np.where(stable, e[late].mean(axis=0), np.inf),
        "early": np.where(stable, e[early].mean(axis=0), np.inf),
        "end_stop": settle.touched_end_stop | tracked.touched_end_stop,
        "circle_radius": np.array([c.radius for c in tracks]),
    }


def table(label: str, m: dict[str, np.ndarray], names=None) -> None:
    n, kept = m["stable"].size, m["stable"]
    names = np.arange(n) if names is None else np.asarray(names)

    def stat(values, scale, unit):
        text = f"{np.median(values) * scale:.2f} / {np.max(values) * scale:.2f} {unit}"
        if kept.any() and not kept.all():  # a lost plant's worst is infinite: say the kept ones' too
            text += f" ({np.max(values[kept]) * scale:.2f} over the {kept.sum()} stabilised)"
        return text

    print(f"\n### {label}\n")
    print("| metric | median / worst | target |")
    print("| --- | ---: | --- |")
    print(f"| stabilised | {m['stable'].sum()} of {n} ({100 * m['stable'].mean():.0f} %) | 100 % |")
    print(f"| settling from 10 cm (to 5 mm) | {stat(m['settling'], 1, 's')} | worst <= 2.0 s |")
    print(f"| circle RMS (10 cm, 10 s) | {stat(m['circle'], 1e3, 'mm')} | worst <= 3 mm |")
    print(f"| steady-state error (last 1 s of {SETTLE_SECONDS:g} s) | {stat(m['steady'], 1e3, 'mm')} | <= 0.5 mm |")
    print(f"| mean error {EARLY[0]:g}-{EARLY[1]:g} s (earlier tables' window) | {stat(m['early'], 1e3, 'mm')} | |")
    print(f"| plate touched an end stop | {m['end_stop'].sum()} of {n} | |")
    shrunk = np.flatnonzero(m["circle_radius"] < CIRCLE_RADIUS)
    if shrunk.size:
        print(f"\ncircle smaller on {shrunk.size} plates too short for {CIRCLE_RADIUS * 1e3:g} mm (plant: radius): "
              + ", ".join(f"{names[i]}: {m['circle_radius'][i] * 1e3:.1f} mm" for i in shrunk))
    if kept.any():  # which plants to look at next
        print("\nworst five of the stabilised (plant: value):\n")
        for name, scale, unit in (("settling", 1, "s"), ("circle", 1e3, "mm"), ("steady", 1e3, "mm")):
            worst = np.flatnonzero(kept)[np.argsort(m[name][kept])[::-1][:5]]
            print(f"- {name}: " + ", ".join(f"{names[i]}: {m[name][i] * scale:.2f} {unit}" for i in worst))
    failed = np.flatnonzero(~m["stable"])
    if failed.size:
        print(f"\nnot stabilised: plants {', '.join(map(str, names[failed[:20]]))}{' ...' if failed.size > 20 else ''}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--plants", type=int, default=200, help="randomised plants")
    parser.add_argument("--seed", type=int, default=15, help="sampler seed (the plants are reproducible)")
    parser.add_argument("--only", type=indices, help="comma-separated indices: those plants of the draw only")
    parser.add_argument("--design-delay", type=design_delay, default=DESIGN_DELAY,
                        help=f"[s] command delay designed for, or '{OWN}': each plant's own")
    parser.add_argument("--design-params", type=Path, help="plant.yaml-format overlay the controller is designed on")
    parser.add_argument("--controller", type=Path, default=ROOT / "config" / "controller.yaml",
                        help="controller.yaml to take the controller from")
    parser.add_argument("--no-effects", action="store_true", help="randomise the parameters and delays only")
    parser.add_argument("--identified", action="store_true",
                        help="design each plant's controller on what a plate-only experiment on it identified")
    parser.add_argument("--identify-valve", action="store_true",
                        help="with --identified: fit the valves' dead band and the muscles' hysteresis too, and "
                        "compensate what was identified (in place of --design-dead-band, --design-hysteresis)")
    parser.add_argument("--true-designs", action="store_true",
                        help="design each plant's controller on its true parameters, delay and valve.*")
    parser.add_argument("--experiment", type=float, default=12.0, help="[s] of each identification experiment")
    parser.add_argument("--jobs", type=int, default=1, help="processes for the identification's fits")
    parser.add_argument("--design-dead-band", type=float,
                        help="[V] valve dead band compensated (default: the top of REALISTIC's range, as too "
                        "much compensation costs less than too little, docs/control.md; 0 with --no-effects)")
    parser.add_argument("--design-hysteresis", type=float,
                        help=f"[Pa] muscle hysteresis compensated (default {BENCH_HYSTERESIS:g}, 0 with --no-effects)")
    args = parser.parse_args()
    print(f"machine: {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f} at start")
    plants = sample_plants(PARAMS, args.plants, args.seed)
    names = list(range(args.plants)) if args.only is None else args.only
    if max(names) >= args.plants:
        parser.error(f"--only: the draw has plants 0-{args.plants - 1}")
    plants = plants.take(names)
    effects = not args.no_effects
    what = "every parameter +-20 %" + (", every effect at its realistic level" if effects else "")
    if args.design_dead_band is None:  # the plants' valves have a dead band only with the effects
        args.design_dead_band = REALISTIC["dead_band"][1] if effects else 0.0
    if args.design_hysteresis is None:
        args.design_hysteresis = BENCH_HYSTERESIS if effects else 0.0
    own = args.design_delay == OWN
    if sum((own, args.identified, args.true_designs)) > 1:
        parser.error(f"--identified, --true-designs and --design-delay {OWN}: one of them")
    config = bench_config(args.controller, 0.0 if own else args.design_delay, args.design_dead_band,
                          args.design_hysteresis)
    design = design_params(args.design_params)
    on = "nominal plant.yaml" if args.design_params is None else args.design_params.name
    designed = f"designed on {on} for {'each plant its own delay' if own else f'{args.design_delay * 1e3:g} ms'}"
    began, cpu = time.perf_counter(), cpu_seconds()
    designs = None
    if own:
        config = per_plant(config, mean_delays(plants))
    elif args.true_designs:
        designs, config = true_designs(plants, config)
        designed = "designed on each plant's true parameters, spring, mean delay and valve.*"
    elif args.identified:
        valve_model = ValveModel(dead_band=True, hysteresis=True) if args.identify_valve else LINEAR
        designs, delays, valves = identified(plants, effects, design, args.experiment, args.design_delay, valve_model,
                                              args.jobs, names)
        config = [replace(c, valve=compensated(c.valve, v)) for c, v in zip(per_plant(config, delays), valves,
                                                                             strict=True)]
        designed = (f"designed on each plant's identified parameters and delay ({args.experiment:g} s plate-only "
                    f"experiments under a loop designed on {on})"
                    + ("; valve dead band and hysteresis as identified" if args.identify_valve else ""))
    compensating = ("" if args.identify_valve or args.true_designs else
                    f", {args.design_dead_band:g} V dead band, {args.design_hysteresis:g} Pa hysteresis")
    m = measure(plants, effects, config, design, designs)
    seconds, cpu = time.perf_counter() - began, cpu_seconds() - cpu
    which = f"{args.plants} plants" if args.only is None else f"plants {args.only} of {args.plants}"
    table(f"{which} (seed {args.seed}; {what}; 5-20 ms command delay), {args.controller.name} "
          f"{designed}{compensating}: {seconds:.0f} s wall, {cpu:.0f} s CPU, "
          f"load average {os.getloadavg()[0]:.2f} at the end", m, names)


if __name__ == "__main__":
    main()
