# Hardware driver parameters (pamplate_driver driver): serial link, command safety and
# the sensor calibration. docs/driver.md explains each; `pamplate_driver calibrate`
# rewrites the touchscreen corner readings and the gyro bias in this file.
/**/driver:  # this node, in any namespace (-r __ns:=/rig1)
  ros__parameters:
    # SCHED_FIFO priority of the loop (1-99, as ros2_control's thread_priority); 0 = normal
    # scheduling. Needs root or an rtprio limit, else a warning (docs/control.md).
    realtime_priority: 50
    # Longest CPU wake-up latency [s] while the node runs (Linux PM QoS, as cyclictest):
    # 0 keeps idle CPUs polling, so timers fire on time; negative: no request. Needs root
    # or write access to /dev/cpu_dma_latency, else a warning (docs/control.md).
    cpu_wakeup_latency: 0.0
    serial:
      port: /dev/ttyACM0           # [path] the Mega's USB serial (a udev symlink is best)
      baud: 250000                 # [bit/s] exact at 16 MHz (docs/protocol.md, baud budget)
      reconnect_period: 0.5        # [s] between attempts to open a missing port
      hello_timeout: 2.5           # [s] wait for the boot HELLO, then ask (at least 1 s: the stock bootloader waits 0.835 s, and a byte then holds it)
      silence_timeout: 0.5         # [s] a connected board silent this long: reopen the port
    commands:
      host_timeout: 0.05           # [s] no valid valve command this long: the driver sends neutral
      firmware_timeout: 0.1        # [s] the firmware's own watchdog (20-1000 ms), later than the host's
      max_age: 0.1                 # [s] refuse commands stamped longer ago than this (or > 10 ms ahead)
    touchscreen:
      # Plate coordinates of the four calibration marks, in the order
      # (-x,-y), (+x,-y), (+x,+y), (-x,+y): 20 mm in from each edge of the 360 x 290 mm plate.
      corner_x: [-0.16, 0.16, 0.16, -0.16]       # [m]
      corner_y: [-0.125, -0.125, 0.125, 0.125]   # [m]
      # Raw readings at those marks. These are the nominal values (full ADC scale across
      # the plate, 511.5 counts at the centre); run `calibrate` on the rig.
      corner_x_raw: [56.83, 966.17, 966.17, 56.83]   # [ADC counts]
      corner_y_raw: [70.55, 70.55, 952.45, 952.45]   # [ADC counts]
      pressure_threshold: 100      # [ADC counts] touch from this pressure reading (sent to the firmware)
    imu:
      gyro_scale: 1.3323124e-4     # [rad/s per LSB] 1/131 deg/s at +-250 deg/s
      gyro_bias: [0.0, 0.0, 0.0]   # [LSB] reading at rest (calibrate measures it)
      accel_scale: 5.9855042e-4    # [m/s^2 per LSB] 9.80665/16384 at +-2 g
