# Controller node parameters (pamplate_control controller). Plant physics: config/plant.yaml.
# docs/control.md explains the design and every value below.
/**/controller:  # this node, in any namespace (-r __ns:=/rig1)
  ros__parameters:
    # SCHED_FIFO priority of the loop (1-99, as ros2_control's thread_priority); 0 = normal
    # scheduling. Needs root or an rtprio limit, else a warning (docs/control.md).
    realtime_priority: 50
    # Longest CPU wake-up latency [s] while the node runs (Linux PM QoS, as cyclictest):
    # 0 keeps idle CPUs polling, so timers fire on time; negative: no request. Needs root
    # or write access to /dev/cpu_dma_latency, else a warning (docs/control.md).
    cpu_wakeup_latency: 0.0
    rate: 200.0                  # [Hz] control loop; the LQR is designed for 1/rate
    feedforward: true            # reference state and input from the trajectory's derivatives
    law: lqr                     # lqr | mpc (switchable at run time: ros2 param set /controller law mpc)
    # ball: balance the ball. plate: no ball on the plate (the plate-only identification experiment,
    # docs/identification.md): the LQR holds the plate level from the IMU alone, its gain designed
    # on the plate's states; neither a silent touchscreen nor no touch is a fault (a stale IMU is).
    mode: ball
    # Bryson's rule (paper Eq. 24): Q_ii = 1/max(x_i)^2, R = 1/max(u)^2. The valves are
    # strong (1 V off neutral is 2.2 MPa/s of pressure slew), so a small voltage budget
    # keeps the plate loop near 20-27 rad/s: fast enough, quiet, tolerant of delays and of a
    # 2x loop-gain error at 20 ms (docs/control.md, "Robustness to gain errors and delay").
    bryson:
      position: 0.04             # [m] ball position error
      velocity: 0.2              # [m/s] ball velocity error
      angle: 0.1                 # [rad] plate angle
      angular_rate: 2.0          # [rad/s] plate angular rate
      pressure_difference: 2.0e+5  # [Pa] muscle-pair pressure difference
      voltage: 0.2               # [V] valve voltage off neutral (0.3 lost a 2x loop-gain error at 20 ms)
    # Explicit weights instead of Bryson's rule (10 / 2 diagonal or 100 / 4 row-major values):
    # lqr:
    #   q: [400.0, 25.0, 400.0, 25.0, 400.0, 4.0, 400.0, 4.0, 1.0e-10, 1.0e-10]
    #   r: [0.25, 0.25]
    estimator:
      touch_position: 5.0e-4     # [m] touchscreen noise per sample (1 ADC count = 0.35 mm)
      gyro_rate: 2.0e-3          # [rad/s] gyro noise per sample (the bias is estimated)
      accelerometer: 0.05        # [m/s^2] accelerometer noise per sample
      ball_acceleration: 0.2     # [m/s^2/sqrt(Hz)] unmodelled ball acceleration
      plate_angular_acceleration: 0.5  # [rad/s^2/sqrt(Hz)] unmodelled plate torque
      pressure_rate: 3.0e+3      # [Pa/s/sqrt(Hz)] unmodelled valve/muscle dynamics
      gyro_bias_drift: 3.0e-4    # [rad/s/sqrt(s)] gyro bias random walk: 0.4 deg/s (1 sigma) in 10 min
      initial_position: 0.2      # [m] std of the estimate at a (re)start
      initial_velocity: 0.5      # [m/s]
      initial_angle: 0.1         # [rad]
      initial_angular_rate: 1.0  # [rad/s]
      initial_pressure_difference: 1.0e+5  # [Pa]
      initial_gyro_bias: 0.02    # [rad/s] std of the gyro bias at the first start (1.1 deg/s)
      imu_delay: 0.0038          # [s] MPU6050 DLPF at 42 Hz: 1/(2 pi 42 Hz)
    failsafe:
      touchscreen_timeout: 0.1   # [s] 20 touchscreen cycles; the estimate coasts through shorter gaps
      imu_timeout: 0.1           # [s] 20 IMU samples
      warmup: 0.1                # [s] estimator settles with neutral valves after a (re)start
      reference_timeout: 0.2     # [s] older set-points: hold the position, drop derivatives
      position_jump: 0.02        # [m] a touchscreen jump this large restarts the estimator
      # Set-points are refused (the last good one is kept) when, over reference_timeout, they
      # come closer to a plate edge than this or need more plate angle than max_plate_angle or
      # more feedforward voltage than the valves have. The reference node plans within its own,
      # tighter limits (config/reference.yaml): these are the controller's last line.
      reference_edge_margin: 0.02  # [m] ball centre to plate edge (ball radius 13 mm)
      max_plate_angle: 0.15      # [rad] 15 mm of muscle stroke at the 0.1 m lever arm (about 20 mm each way at 10 % initial contraction)
    # Transport delays designed for (docs/control.md, "Delays"): the law gets the state
    # predicted to when its command acts, with the commands still in flight.
    delay:
      command: 0.0               # [s] period to valve (USB, driver, valve electronics)
      sensor: 0.0                # [s] how much stamps lag the sample instants (driver: 0)
    # The valves' dead band (docs/control.md, "Valve dead band"): the loop adds its half-width
    # to the law's command in the command's direction, ramped in over the smoothing (no chatter
    # at zero). 0 = off: the simulated valve has none, and compensating 0.1 V on a valve
    # without one left 2.6 mm of limit cycle. Set it to your valve's (too much is milder
    # than too little: 0.05 V short of a 0.1 V dead band left 9.5 mm).
    valve:
      dead_band: [0.0, 0.0]      # [V] half-width around neutral, x and y valve
      dead_band_smoothing: 0.02  # [V]
      # The muscles' pressure-force hysteresis (Bouc-Wen: torque K (dp - H z), z built up over
      # hysteresis_width of travel; H < W): the loop follows z through a valve model and opens the
      # valves so that dp - H z moves as the design's dp. 0 = off: the simulated muscles have
      # none. Set it to your muscles' (docs/control.md, "Muscle hysteresis compensation"):
      # too much is a relay (19 kPa on a 15 kPa plant left 2.3 mm of error, 15 kPa 0.24 mm).
      hysteresis: [0.0, 0.0]     # [Pa] H, x and y muscle pair
      hysteresis_width: [2.0e+4, 2.0e+4]  # [Pa] W
    # Offset-free control (docs/control.md, "Offset-free control and delays"): constant
    # disturbances learnt per axis as random walks, compensated in the reference and the
    # feedforward. All 0: off (the filter without them). The valve offset's drift sets how
    # fast its estimate follows: faster (0.1) made a 2x loop-gain error at 20 ms unstable
    # (docs/control.md, "Robustness"); the large initial std still learns it in about 1 s.
    disturbance:
      level_drift: 0.1           # [rad/sqrt(s)] plate-level offset (angle the ball rests at)
      input_drift: 0.003         # [V/sqrt(s)] input-equivalent valve offset (unequal muscles)
      initial_level: 0.03        # [rad] std at the first start (1.7 deg)
      initial_input: 0.2         # [V] std at the first start
    excitation:                  # identification input (docs/identification.md); off at amplitude 0
      amplitude: 0.0             # [V] PRBS of +- this added to the law's command, per axis
      bit_period: 0.02           # [s] each bit held this long (4 control periods)
      start: 1.0                 # [s] after the loop went active
      levels: 1                  # each bit +- amplitude k / levels, k = 1 .. levels (1: binary)
    # Model predictive control (law: mpc, docs/control.md "MPC"): the same model, with
    # limits. Its weights are Bryson's rule on its own limits (mpc.bryson.*), tighter on
    # position than the LQR's: the plate-angle limit, not the weights, keeps it gentle.
    mpc:
      horizon: 30                # [periods] 0.15 s at 200 Hz; the LQR's cost-to-go beyond
      max_angle: 0.095           # [rad] plate angle (soft); 5 % under the 0.1 rad of reference.yaml for the model error
      edge_margin: 0.03          # [m] ball centre to plate edge (soft)
      slew_rate: 0.0             # [V/s] valve voltage change (hard); 0 = no limit
      tail: 60                   # [periods] plate angle checked 0.3 s past the horizon under the terminal LQR (soft); 0 = not
      tail_stride: 20            # [periods] between the tail's checks (3 checks)
      slack_weight: 200.0        # [-] cost per unit of soft-limit violation (scaled units; 100 let the plate reach 0.101 rad from 15 cm)
      tolerance: 2.0e-3          # [-] OSQP eps_abs and eps_rel
      time_budget: 0.002         # [s] past this the period's command is the LQR's
      bryson:
        position: 0.01           # [m]
        velocity: 0.2            # [m/s]
        angle: 0.1               # [rad]
        angular_rate: 2.0        # [rad/s]
        pressure_difference: 2.0e+5  # [Pa]
        voltage: 0.3             # [V]
