# One point of a joint trajectory (standard trajectory_msgs/JointTrajectoryPoint): our arm driver for
# ros2_control sends one position point per control period.
float64[] positions
float64[] velocities
float64[] accelerations
float64[] effort
builtin_interfaces/Duration time_from_start
