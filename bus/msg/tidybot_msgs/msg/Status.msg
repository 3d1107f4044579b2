# A node's report on <robot>/status/<node>: rejected commands and why, watchdog, counters.
uint8 OK=0
uint8 WARN=1
uint8 ERROR=2

std_msgs/Header header
uint8 level
string node
string code                 # machine-readable reason: nan_target, watchdog, not_controller, ...
string message              # for people
diagnostic_msgs/KeyValue[] values
