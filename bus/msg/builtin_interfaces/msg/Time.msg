# Time since the clock's epoch (standard builtin_interfaces/Time).
int32 sec
uint32 nanosec
