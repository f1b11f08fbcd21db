# Physical parameters of the ball-and-plate rig: the single source of truth, read by
# the simulator and the controller (as a ROS parameters file for every node: "/**")
# and by the offline tools (pamplate_sim.plant.load_plant_params). SI units.
# Values are Table 1 of Benic, Santek, Situm, "Ball and plate mechanism actuated with
# pneumatic artificial muscles", except where a comment says why not.
# docs/model.md derives the model and lists every correction made to the paper.
/**:
  ros__parameters:
    plant:
      ball_mass: 0.067             # m_b [kg]
      ball_radius: 0.013           # r [m]
      plate_mass: 2.7              # m_p [kg]
      plate_width: 0.360           # w [m], along x (beam 1: J_p = m_p w^2 / 12)
      plate_length: 0.290          # l [m], along y (beam 2: J_p = m_p l^2 / 12)
      gravity: 9.81                # g [m/s^2]
      muscle_diameter: 0.010       # D_0 [m], Festo DMSP-10
      braid_angle: 0.3839724       # alpha_0 [rad] = 22 deg
      initial_contraction: 0.1     # epsilon_0 [-]
      # Not in the paper: distance from the spherical joint to the muscle attachment.
      # 0.10 m keeps a +-0.1 rad tilt within +-10 mm of muscle stroke (DMSP-10-200:
      # 200 mm nominal length, 25 % maximum contraction). Measure it on your rig.
      lever_arm: 0.10              # L [m]
      # The paper's 1.1105 "Pa/V" is 1.1105 bar/V: 5 V off neutral then gives 5.6 bar,
      # just under a 6 bar supply, while 1.1 Pa could not move the plate at all.
      # One per valve: an identified gain (pamplate-identify) also holds its beam's
      # inertia error, and the beams' differ (docs/identification.md).
      valve_gain_x: 1.1105e+5      # K_v of beam x's valve [Pa/V], per volt off neutral, steady state
      valve_gain_y: 1.1105e+5      # K_v of beam y's valve [Pa/V]
      valve_time_constant: 0.05    # tau_v [s]
      valve_neutral_voltage: 5.0   # [V] spool centred (2.5 V PWM x 2)
      valve_min_voltage: 0.0       # [V]
      valve_max_voltage: 10.0      # [V]
      # |p_A - p_B| cannot exceed the supply pressure (6 bar; DMSP-10 rated to 8 bar).
      pressure_difference_limit: 6.0e+5  # [Pa]
      # Not in the paper: a tilt lengthens one muscle of a pair and shortens the other, so
      # each pair is a spring, torque -k_theta theta, one per beam (its muscles' own pressure
      # and length). Tondu-Lopez (docs/model.md section 3):
      # k_theta = 4 a (1 - eps0) p0 L^2 (pi D0^2/4) / l0, a = 3/tan^2(alpha0), here at a mean
      # pressure p0 = 1.5 bar and a muscle length l0 = 0.2 m (DMSP-10-200) that is 38.97.
      # 0 here: the paper's model (the default simulated plant and the design the demo and
      # the MPC targets are measured on). Identify yours and pass it as an overlay.
      muscle_stiffness_x: 0.0      # k_theta of beam x's pair [N m/rad]
      muscle_stiffness_y: 0.0      # k_theta of beam y's pair [N m/rad]
