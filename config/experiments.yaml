# Experiment scenarios: `ros2 run pamplate_bringup launch --scenario NAME --record` runs one,
# `ros2 run pamplate_bringup experiments` runs them all (one bag and one report each, and a
# summary table). docs/experiments.md describes every key.
#   duration    [s] from the moment every node is up
#   parameters  per-node parameter overrides at start-up (on top of config/<node>.yaml)
#   events      at [s]: place_ball {x, y, vx, vy} [m, m/s] | push {dx, dy, dvx, dvy} [m, m/s]
#               | reset {} | set_parameters {node, parameters}
# comparisons: name -> scenarios (the same experiment, one setting changed): after they ran,
# a side-by-side table and an overlay figure in <out>/compare-<name>.
defaults:
  mode: sim

scenarios:
  # The README's demo: placed off centre, stabilized, then the circle.
  demo:
    description: ball placed 100 mm off centre, stabilized, then follows the circle
    duration: 30.0
    parameters:
      reference: {trajectory: center}
    events:
      - {at: 0.5, place_ball: {x: 0.08, y: -0.06}}
      - {at: 10.0, set_parameters: {node: reference, parameters: {trajectory: circle}}}

  # The paper's Fig. 4/5: equilibrium with disturbances.
  disturbances:
    description: ball held at the centre and pushed three times
    duration: 20.0
    parameters:
      reference: {trajectory: center}
    events:
      - {at: 2.0, push: {dvx: 0.15}}
      - {at: 8.0, push: {dvy: -0.15}}
      - {at: 14.0, push: {dvx: -0.1, dvy: 0.1}}

  # The paper's Fig. 6: trajectory tracking.
  circle:
    description: circle from the start
    duration: 25.0
    parameters:
      reference: {trajectory: circle}

  figure8:
    description: figure-eight from the start
    duration: 25.0
    parameters:
      reference: {trajectory: figure8}

  # Model mismatch: the simulated ball is 30 % heavier than the controller believes.
  heavy_ball:
    description: centre hold with a 30 % heavier simulated ball, placed off centre
    duration: 12.0
    parameters:
      reference: {trajectory: center}
      simulator: {plant.ball_mass: 0.0871}
    events:
      - {at: 0.5, place_ball: {x: -0.08, y: 0.05}}

  # Sim-to-real: the demo's placement and circle on a plant that is not the design model, drawn
  # with seed 7 (the simulator's randomize_seed: every plant.yaml parameter within +-20 %, every
  # effect of docs/model.md section 9 on). The report names the plant and flags the end stops.
  # Any scenario runs on one: `launch --scenario NAME --randomize-plant SEED`.
  random_plant:
    description: the demo on a randomised plant (seed 7)
    duration: 20.0
    parameters:
      reference: {trajectory: center}
      simulator: {randomize_seed: 7}
    events:
      - {at: 0.5, place_ball: {x: 0.08, y: -0.06}}
      - {at: 10.0, set_parameters: {node: reference, parameters: {trajectory: circle}}}

  # The two control laws on the same placements and circle (controller parameter `law`):
  # `experiments --only law_lqr law_mpc` runs both and compares them (comparisons: below).
  law_lqr: &law_comparison
    description: LQR; placed 10 cm off centre, then diagonally, then the circle
    duration: 28.0
    parameters:
      reference: {trajectory: center}
      controller: {law: lqr}
    events:
      - {at: 0.5, place_ball: {x: 0.1, y: 0.0}}
      - {at: 5.0, place_ball: {x: -0.07, y: 0.07}}
      - {at: 10.0, set_parameters: {node: reference, parameters: {trajectory: circle}}}

  law_mpc:
    <<: *law_comparison
    description: MPC; placed 10 cm off centre, then diagonally, then the circle
    parameters:
      reference: {trajectory: center}
      controller: {law: mpc}

  # Identification (docs/identification.md): the controller holds the ball at the centre
  # and adds a PRBS of 0.1 V (20 ms bits) to both valve commands, designed for a guessed
  # 10 ms command delay; `identify <bag>` then fits the loop gain, the valve lag, the delay,
  # the gyro bias, the level offset and the rolling gain. On the rig: `--hardware`.
  identify_ball: &identification
    description: ball held at the centre, PRBS of 0.1 V on both valves (for `identify`)
    duration: 25.0
    parameters:
      reference: {trajectory: center}
      controller: {excitation.amplitude: 0.1, excitation.bit_period: 0.02, excitation.start: 1.0,
                   delay.command: 0.01}

  # The same on a simulated plant that is not the design model (valves slower than plant.yaml's,
  # x's 20 % stronger, y's 10 % weaker): what `identify` finds should be these values, not plant.yaml's.
  identify_mismatch:
    <<: *identification
    description: identify_ball on a plant with valve gains 1.33e5 and 1.0e5 Pa/V and valve_time_constant 0.06 s
    parameters:
      reference: {trajectory: center}
      controller: {excitation.amplitude: 0.1, excitation.bit_period: 0.02, excitation.start: 1.0,
                   delay.command: 0.01}
      simulator: {plant.valve_gain_x: 1.3326e+5, plant.valve_gain_y: 0.99945e+5, plant.valve_time_constant: 0.06}

  # The plate alone (no ball; on the rig see docs/identification.md): the controller holds the
  # plate level from the IMU (mode: plate) and adds the same PRBS. `identify` fits the loop gain,
  # the valve lag, the delay and the gyro bias; `identify <plate bag> <ball bag>` adds the ball's.
  identify_plate: &plate_identification
    description: no ball, plate held level from the IMU, PRBS of 0.1 V on both valves (for `identify`)
    duration: 25.0
    parameters:
      controller: {mode: plate, excitation.amplitude: 0.1, excitation.bit_period: 0.02, excitation.start: 1.0,
                   delay.command: 0.01}
      simulator: {ball: false}

  # identify_plate for `identify --dead-band --hysteresis`: the PRBS must open the valve well past
  # its dead band and turn the hysteresis over. At 0.1 V (a dead band of up to 0.1 V) the fit
  # could not tell the hysteresis from the loop gain on some plants; under one amplitude it
  # cannot tell the dead band from the gain (the valve opens by the amplitude less the dead
  # band), so the bits take four amplitudes, 0.075-0.3 V (docs/identification.md). On the
  # default simulated plant (no muscle spring) it tilts the plate past the fit's linear range
  # (`identify` warns); the randomised plants' springs keep theirs within it.
  identify_plate_valve:
    <<: *plate_identification
    description: identify_plate with a 4-level PRBS of up to 0.3 V (for `identify --dead-band --hysteresis`)
    parameters:
      controller: {mode: plate, excitation.amplitude: 0.3, excitation.levels: 4, excitation.bit_period: 0.02,
                   excitation.start: 1.0, delay.command: 0.01}
      simulator: {ball: false}

  # identify_plate on identify_mismatch's valves.
  identify_plate_mismatch:
    <<: *plate_identification
    description: identify_plate on a plant with valve gains 1.33e5 and 1.0e5 Pa/V and valve_time_constant 0.06 s
    parameters:
      controller: {mode: plate, excitation.amplitude: 0.1, excitation.bit_period: 0.02, excitation.start: 1.0,
                   delay.command: 0.01}
      simulator: {ball: false, plant.valve_gain_x: 1.3326e+5, plant.valve_gain_y: 0.99945e+5, plant.valve_time_constant: 0.06}

comparisons:
  laws: [law_lqr, law_mpc]

