# Simulator node parameters (pamplate_sim simulator). Plant physics: config/plant.yaml.
# Sensor values follow the rig: a 17-inch 4-wire touchscreen read by the Mega's 10-bit
# ADC, and an MPU6050 (+-250 deg/s, +-2 g, DLPF ~42 Hz). docs/simulation.md explains each.
/**/simulator:  # this node, in any namespace (-r __ns:=/rig1)
  ros__parameters:
    # 1.0: wall-clock real time, stamps are wall time. Any other value publishes /clock
    # and stamps with simulated time: 0.0 as fast as possible, e.g. 5.0 five times real time.
    real_time_factor: 1.0
    # SCHED_FIFO priority of the loop (1-99, as ros2_control's thread_priority); 0 = normal
    # scheduling. Needs root or an rtprio limit, else a warning (docs/control.md).
    realtime_priority: 50
    # Longest CPU wake-up latency [s] while the node runs (Linux PM QoS, as cyclictest):
    # 0 keeps idle CPUs polling, so timers fire on time; negative: no request. Needs root
    # or write access to /dev/cpu_dma_latency, else a warning (docs/control.md).
    cpu_wakeup_latency: 0.0
    integration_step: 5.0e-3     # [s] largest RK4 step (at most 5 ms); the plant steps from event to event
    command_timeout: 0.05        # [s] a valve command is held this long, then valves neutral (as the driver's host watchdog)
    command_max_age: 0.1         # [s] refuse commands stamped longer ago (or > 10 ms ahead), as the driver's commands.max_age
    diagnostics_period: 1.0      # [s] of simulated time between /diagnostics messages
    seed: -1                     # noise seed; -1 draws a fresh one
    # -1: simulate the plant of plant.yaml. >= 0: a plant drawn with this seed around it (every
    # parameter within +-20 %, every effect of docs/model.md section 9 at a realistic level; the
    # delays are not simulated here), named in the log and in /diagnostics ("simulated plant").
    randomize_seed: -1
    # false: no ball on the plate (the plate-only identification experiment, docs/identification.md):
    # the plant without the ball's terms (its mass 0), the touchscreen never reports a touch, and
    # sim/place_ball and sim/push are refused. Set at start-up only.
    ball: true
    initial_x: 0.0               # [m] ball position after start-up and sim/reset
    initial_y: 0.0               # [m]
    paused: false                # time stands still (no steps, no messages) until set false; the launcher starts paused
    # Lock-step (launch --lockstep): simulated time advances one lockstep_period at a time, each
    # once the controller (use_sim_time) has sent that period's valve command; publishes /clock,
    # real_time_factor unused. A busy machine makes the run slower, never different.
    lockstep: false
    lockstep_period: 5.0e-3      # [s] the controller's period (1 / rate in controller.yaml); the launcher sets it
    lockstep_timeout: 2.0        # [s] wall-clock wait for the command; then the stall is logged and time goes on
    touchscreen:
      rate: 200.0                # [Hz] read cycles (X, then Y, then pressure)
      x_to_y_delay: 1.0e-3       # [s] X sample to Y sample
      adc_max_counts: 1023       # [counts] 10-bit ADC
      x_offset_counts: 0.0       # [counts] reading error at the centre (0: calibrated)
      y_offset_counts: 0.0       # [counts]
      x_gain: 1.0                # [-] scale error (1: calibrated)
      y_gain: 1.0                # [-]
      noise_counts: 1.5          # [counts] std of one ADC sample (before the median)
      median_samples: 5          # [-] the firmware takes the median of 5
      pressure_counts: 600.0     # [counts] pressure reading with the ball on the screen
      pressure_noise_counts: 10.0  # [counts]
      touch_threshold_counts: 100.0  # [counts] above this the firmware reports a touch
    imu:
      rate: 200.0                # [Hz]
      gyro_lsb_per_dps: 131.0    # [LSB/(deg/s)] +-250 deg/s range
      accel_lsb_per_g: 16384.0   # [LSB/g] +-2 g range
      lowpass_cutoff: 42.0       # [Hz] DLPF setting 3
      gyro_noise_std: 7.0e-4     # [rad/s] 0.005 deg/s/sqrt(Hz) over the DLPF bandwidth
      accel_noise_std: 0.03      # [m/s^2] 400 ug/sqrt(Hz) over the DLPF bandwidth
      gyro_bias: [0.0017, -0.0017, 0.0]   # [rad/s] residual after the start-up calibration (0.1 deg/s)
      accel_bias: [0.0, 0.0, 0.0]         # [m/s^2]
      mount_position: [0.0, 0.0, 0.0]     # [m] from the pivot, plate frame (mounted at the pivot)
