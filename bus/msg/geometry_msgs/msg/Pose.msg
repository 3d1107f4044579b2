# Standard geometry_msgs/Pose.
Point position
Quaternion orientation
