# Standard std_msgs/Header: robot-clock stamp and coordinate frame of the data.
builtin_interfaces/Time stamp
string frame_id
