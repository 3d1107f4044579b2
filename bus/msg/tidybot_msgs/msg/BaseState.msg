# Holonomic base state, published by the base daemon at its control rate on <robot>/base/state.
uint8 MODE_IDLE=0
uint8 MODE_POSE=1
uint8 MODE_VELOCITY=2
uint8 MODE_BRAKING=3
uint8 MODE_ESTOP=4

std_msgs/Header header   # frame_id: odom
float64[3] pose          # x [m], y [m], theta [rad] in odom (reset at episode start)
float64[3] velocity      # vx, vy [m/s] in odom, omega [rad/s]
float64[3] target        # pose target being tracked (equal to pose when holding)
float64 command_age_s    # seconds since the last accepted command
uint8 mode
