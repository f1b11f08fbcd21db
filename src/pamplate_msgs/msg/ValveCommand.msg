# Command to the two proportional 5/3 valves (Festo MPYE-5), as the analog voltage at
# the valve's set-point input. 0 V and 10 V are the spool's end positions and 5 V the
# neutral spool (ports closed, muscle pressures held). The Arduino makes this voltage
# from a 0-5 V PWM through a x2 PWM-to-voltage converter.
# Valve x drives muscle pair x, which tilts the plate by theta_x and moves the ball
# along x; valve y likewise for y. A voltage above neutral raises the +x (+y) edge.

float64 NEUTRAL_VOLTAGE = 5.0   # [V] spool centred, no flow
float64 MIN_VOLTAGE = 0.0       # [V] lower limit of the valve input
float64 MAX_VOLTAGE = 10.0      # [V] upper limit of the valve input

std_msgs/Header header          # stamp: when the command was computed
float64 valve_x                 # [V] valve of muscle pair x, in [MIN_VOLTAGE, MAX_VOLTAGE]
float64 valve_y                 # [V] valve of muscle pair y, in [MIN_VOLTAGE, MAX_VOLTAGE]
uint32 sequence                 # counts up by one per command; the firmware echoes it
