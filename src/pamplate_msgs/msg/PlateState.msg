# The 10-element state of the ball-and-plate model, in the order of the paper's Eq. 23:
# [x, x_dot, y, y_dot, theta_x, theta_x_dot, theta_y, theta_y_dot, dp_x, dp_y].
# Used for the controller's estimate and for the simulator's ground truth.
# theta_x is the plate angle that moves the ball along x (the paper's theta_1, q_3):
# positive raises the +x edge, i.e. theta_x = -(rotation about the plate's y axis).
# theta_y (the paper's theta_2, q_4) positive raises the +y edge (= rotation about x).

std_msgs/Header header   # stamp: time the state refers to; frame_id: plate frame
float64 x                # [m] ball position along the plate's x axis
float64 x_dot            # [m/s]
float64 y                # [m] ball position along the plate's y axis
float64 y_dot            # [m/s]
float64 theta_x          # [rad] plate angle, ball-x direction
float64 theta_x_dot      # [rad/s]
float64 theta_y          # [rad] plate angle, ball-y direction
float64 theta_y_dot      # [rad/s]
float64 dp_x             # [Pa] pressure difference p_A - p_B of muscle pair x
float64 dp_y             # [Pa] pressure difference p_A - p_B of muscle pair y
# Simulator only (state/true; always false on an estimate): the plate met its mechanical
# end stop along that axis (|theta| reached the limit, the angle saturated with an impact)
# at least once since the previous message.
bool at_end_stop_x
bool at_end_stop_y
