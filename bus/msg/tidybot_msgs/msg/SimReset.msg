# Request to the simulator's <robot>/sim/reset queryable: a new episode from a seed.
std_msgs/Header header
string task                 # cube_to_bin | lift_cube
uint64 seed
