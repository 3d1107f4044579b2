# Emergency stop on <robot>/estop. Latched by every daemon: all motion stops until an explicit reset.
std_msgs/Header header
bool engaged                # true: stop; false: explicit reset
string source
string reason
