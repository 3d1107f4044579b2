# Command to the base daemon on <robot>/base/cmd, from the controller that holds control.
uint8 MODE_POSE=0
uint8 MODE_VELOCITY=1

std_msgs/Header header   # frame_id: odom
uint8 mode
string source            # teleop | policy | expert | replay; others are ignored and counted
float64[3] target        # MODE_POSE: x [m], y [m], theta [rad] in odom
                         # MODE_VELOCITY: vx, vy [m/s], omega [rad/s] in the base frame
