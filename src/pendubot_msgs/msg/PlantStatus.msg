# The plant's (sim's or driver's) view of its torque gate and newest sample, for the supervisor
# and monitors: at the plant's status_rate, and at once when the gate latches a fault.
std_msgs/Header header        # stamp of the newest joint sample
float64[2] position           # its [q1, q2], rad, as joint_states carried it
float64 effort_applied        # N*m applied from that sample on
float64 effort_applied_max    # largest |effort_applied| since the previous status, N*m
bool torque_enabled           # the gate is open: a live enable and no fault
string fault                  # the fault latched in the gate ('' none): reason[: detail]
uint32 arm_id                 # arm_id of the enable the fault latched under / the gate holds
uint64 samples                # joint samples since start
uint64 commands_refused       # commands refused for a fault since start
uint64 commands_foreign       # commands refused for a token that is not the enable's since
                              # start: ignored (the command in force stays), not a fault
uint64 commands_late          # commands refused as late (answering a sample older than
                              # max_command_age) since start: counted, not a fault
uint64 samples_starved        # samples taken while the gate was open but the newest command
                              # older than command_timeout (zero torque: a torque dropout)
float64 command_gap_max       # longest time between two accepted commands since the
                              # previous status, s (0: fewer than two)
