# A lock-stepped node's answer to a tick of the simulated clock, on <robot>/sim/ack: it has taken in every
# message stamped at or before the tick and published everything it sends in reply. The simulator waits for
# the answers of its alive lock-stepped nodes before the next tick.
std_msgs/Header header      # stamp: the stamp of the tick answered
string node                 # the answering node's name
uint64 tick                 # the tick answered
