# Status of the pendubot supervisor (safety cut-off and setpoint cycling), and a summary of
# the rig for dashboards and monitors: one topic at status_rate instead of every sample.
std_msgs/Header header
bool armed                  # the plant is enabled only while armed
bool torque_enabled         # what the supervisor's newest supervisor/enable says
bool fault                  # a latched fault holds zero torque until re-armed
string fault_reason         # empty when no fault
string[] active_conditions  # conditions failing now (stale_joint_states, out_of_bounds, ...)
float64 joint_state_age     # s since the last plant/status (the plant's newest joint sample)
float64 controller_state_age  # s since the last controller/state
float64 effort_applied      # N*m the plant reports applying (plant/status)
float64 effort_applied_max  # largest |applied| the plant reported since the previous status, N*m
float64[2] position         # the plant's newest joint sample [q1, q2], rad
float64 sample_stamp        # its stamp, s (plant stamp clock); nan before the first
uint64 samples              # joint samples the plant has taken
uint8 mode_id               # the controller's mode (ControllerState.MODE_*), from controller/state
string mode
float64 mode_since          # stamp of the controller/state that entered this mode, s
uint32 setpoint_index       # index in the setpoint list; 0 when not cycling
float64[4] x_setpoint
uint64 faults_total
