# Command to the arm daemon on <robot>/arm/cmd.
uint8 MODE_TOOL_POSE=0
uint8 MODE_JOINTS=1

std_msgs/Header header      # frame_id: base_link (the arm's base)
uint8 mode
string source               # teleop | policy | expert | replay
geometry_msgs/Pose tool_pose  # MODE_TOOL_POSE: tool_frame target in base_link
float64[7] joints           # MODE_JOINTS: joint targets [rad]
float64 gripper             # 0 open .. 1 closed
