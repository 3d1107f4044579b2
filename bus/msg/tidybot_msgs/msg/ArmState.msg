# Kinova Gen3 + Robotiq 2F-85 state, published by the arm daemon at its control rate on <robot>/arm/state.
uint8 MODE_IDLE=0
uint8 MODE_TRACKING=1
uint8 MODE_HOLDING=2
uint8 MODE_ESTOP=3

std_msgs/Header header      # frame_id: base_link (the arm's base)
float64[7] position         # joint_1 .. joint_7 [rad]
float64[7] velocity         # [rad/s]
geometry_msgs/Pose tool_pose  # 2F-85 tool_frame in base_link
float64 gripper             # 0 open .. 1 closed
float64 command_age_s
uint8 mode
