# Ball position from the resistive 4-wire touchscreen. The screen can measure only one
# axis at a time: X is read first, then Y, so each coordinate has its own sample time.

std_msgs/Header header            # stamp: time of the later (Y) sample; frame_id: plate frame
builtin_interfaces/Time x_stamp   # time the X coordinate was sampled
builtin_interfaces/Time y_stamp   # time the Y coordinate was sampled
bool touching                     # the ball presses the screen (pressure above threshold)
float64 x                         # [m] ball centre along the plate's x axis, 0 at the plate centre; NaN when not touching
float64 y                         # [m] ball centre along the plate's y axis, 0 at the plate centre; NaN when not touching
uint16 x_raw                      # [ADC counts, 0-1023] X voltage divider reading (median of the samples)
uint16 y_raw                      # [ADC counts, 0-1023] Y voltage divider reading (median of the samples)
uint16 pressure_raw               # [ADC counts, 0-1023] touch pressure reading; 0 when nothing touches
