# A joint trajectory (standard trajectory_msgs/JointTrajectory), as ros2_control's
# joint_trajectory_controller reads it on <controller>/joint_trajectory.
std_msgs/Header header
string[] joint_names
JointTrajectoryPoint[] points
