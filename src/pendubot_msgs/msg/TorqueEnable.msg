# The supervisor's enable for the plant (sim or driver): the gate on the command path.
# The plant applies effort_command only while it holds a valid enable: the newest TorqueEnable
# says enabled and was received less than `lease` s ago. The supervisor sends one at every
# watchdog tick and at once on every change, so a dead supervisor withdraws it by silence.
# The plant checks the limits below itself; a violation zeroes the torque at once and latches
# in the plant until an enable with a higher arm_id (a later arming) arrives.
std_msgs/Header header      # stamp: when the supervisor sent it
bool enabled
float64 lease               # s: the enable lapses this long after it was received
float64 effort_limit        # N*m: |effort_command| above this is a fault
float64 max_command_age     # s: a command answering a sample older than the plant's newest by
                            # more than this (or stamped that far ahead of it) is a fault
uint32 arm_id               # counts the supervisor's armings
bool balance                # the controller balances: the bound below applies
float64 q1_setpoint         # rad, the balance setpoint's shoulder angle
float64 max_balance_error   # rad: |wrap(q1 - q1_setpoint)| above this is a fault
string reason               # why not enabled ('' when enabled)
uint64 sequence             # counts enables sent
uint64 command_token        # drawn at random at each arming; the plant applies only
                            # effort_commands that carry it (0: no check). It keeps stray
                            # publishers off the command path (a teleop node, another rig's
                            # controller, a bag replay), not one that reads this topic.
