# Standard geometry_msgs/PoseStamped.
std_msgs/Header header
Pose pose
