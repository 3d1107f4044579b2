# Episode control on <robot>/episode/event.
uint8 START=0
uint8 END=1
uint8 RESET=2
uint8 HANDOVER=3

std_msgs/Header header
uint8 kind
uint32 episode_index
string task
uint64 seed
string controller           # in charge after this event: teleop | policy | expert | replay | none
bool success                # END: whether the task succeeded
string detail
