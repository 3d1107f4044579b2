# The simulated clock, on <robot>/sim/clock once per control tick while the simulator runs on simulated time.
# Nodes on simulated time stamp with the newest tick's header stamp (rosgraph_msgs/Clock carries no header,
# and every message on this bus has one).
std_msgs/Header header      # stamp: the simulated time now
uint64 tick                 # control ticks since the episode's reset
float64 dt                  # seconds per tick
bool lockstep               # whether the simulator waits for its lock-stepped clients each tick
uint32 episode              # resets so far (0 before the first): a change means a new scene
