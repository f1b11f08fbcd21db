# Reference node parameters (pamplate_control reference). docs/control.md describes them.
# Switch at run time, e.g.  ros2 param set /reference trajectory circle
/**/reference:  # this node, in any namespace (-r __ns:=/rig1)
  ros__parameters:
    rate: 100.0                  # [Hz] set-points per second
    trajectory: center           # center | circle | figure8 | square
    center_x: 0.0                # [m] centre of every trajectory
    center_y: 0.0                # [m]
    transition_time: 2.0         # [s] smooth blend from the old trajectory to the new one
    circle:
      radius: 0.1                # [m]
      period: 10.0               # [s] per revolution
      direction: 1               # 1 counter-clockwise, -1 clockwise
    figure8:
      amplitude_x: 0.1           # [m]
      amplitude_y: 0.08          # [m] (y at twice the frequency)
      period: 10.0               # [s]
    square:
      side: 0.15                 # [m]
      period: 12.0               # [s] per lap, rest to rest at each corner
    limits:
      edge_margin: 0.03          # [m] ball centre to plate edge, at least
      max_plate_angle: 0.1       # [rad] muscle stroke (see lever_arm in plant.yaml)
      max_voltage: 2.5           # [V] feedforward voltage off neutral; the rest is for feedback
      max_pressure_fraction: 0.5 # [-] of plant.pressure_difference_limit
