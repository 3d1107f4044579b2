# A span of time (standard builtin_interfaces/Duration).
int32 sec
uint32 nanosec
