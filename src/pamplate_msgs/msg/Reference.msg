# Set-point for the ball: position and its time derivatives up to the fourth. The
# linear model is flat in the ball position, so these give the controller the whole
# reference state and feedforward (plate angle needs the acceleration, its rate the
# jerk, the muscle pressure the snap).

std_msgs/Header header   # stamp: time the set-point is for; frame_id: plate frame
string trajectory        # name of the trajectory generator (center, circle, figure8, square, ...)
float64 x                # [m]
float64 y                # [m]
float64 x_dot            # [m/s]
float64 y_dot            # [m/s]
float64 x_ddot           # [m/s^2]
float64 y_ddot           # [m/s^2]
float64 x_jerk           # [m/s^3]
float64 y_jerk           # [m/s^3]
float64 x_snap           # [m/s^4]
float64 y_snap           # [m/s^4]
