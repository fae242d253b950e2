# Status of the pendubot supervisor (safety cut-off and setpoint cycling).
std_msgs/Header header
bool armed                  # commands are forwarded to the plant only while armed
bool fault                  # a latched fault holds zero torque until re-armed
string fault_reason         # empty when no fault
string[] active_conditions  # conditions failing now (stale_joint_states, out_of_bounds, ...)
float64 joint_state_age     # s since the last joint_states sample
float64 controller_state_age  # s since the last controller/state
float64 command_age         # s since the last controller command
float64 effort_forwarded    # N*m last sent on the plant's command topic
uint32 setpoint_index       # index in the setpoint list; 0 when not cycling
float64[4] x_setpoint
uint64 faults_total
