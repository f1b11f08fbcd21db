# What the controller is doing and why, once per control period.

uint8 MODE_WAITING = 0    # no valid sensor data yet: valves neutral
uint8 MODE_ACTIVE = 1     # closed loop running
uint8 MODE_FAILSAFE = 2   # a fault holds the valves at neutral; resumes when it clears

uint32 FAULT_TOUCHSCREEN_STALE = 1   # no touchscreen sample within the allowed age
uint32 FAULT_IMU_STALE = 2           # no IMU sample within the allowed age
uint32 FAULT_BALL_LIFTED = 4         # the touchscreen reports no touch
uint32 FAULT_NON_FINITE = 8          # NaN or Inf in a measurement, reference or the estimate
uint32 FAULT_BALL_OFF_PLATE = 16     # estimated ball position outside the plate
uint32 FAULT_CONFLICTING_PUBLISHERS = 32  # a second publisher of reference, touchscreen, imu or valve_command

std_msgs/Header header
string controller        # name of the control law in use (lqr, mpc)
uint8 mode               # one of MODE_*
uint32 faults            # bit set of FAULT_*; 0 when healthy
bool saturated_x         # valve x command was clipped to its limits this period
bool saturated_y         # valve y command was clipped to its limits this period
string message           # human-readable reason for the mode, empty when active and healthy
float64 solve_time       # [s] wall time of the law's optimisation this period (0 for LQR)
uint32 iterations        # solver iterations this period (0 for LQR)
bool constraint_active   # a constraint of the optimisation was active this period
bool fell_back           # the optimisation failed or ran out of time: the LQR command was used
