# The simulator's judgement of the current episode: the reply of <robot>/sim/reset and <robot>/sim/judge.
std_msgs/Header header      # stamp: simulated time of the judgement
string task
uint64 seed
bool success
bool timed_out
float64 elapsed_s           # simulated seconds since the reset
float64 success_time_s      # when the task was first done; -1 if not (yet)
float64 base_distance_m     # path length driven
float64 max_cube_lift_m
uint32 grasps
uint32 releases
float64[3] cube_position    # odom frame
