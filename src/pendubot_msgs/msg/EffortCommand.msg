# Shoulder torque command, N*m (REP-103). The elbow is unactuated.
# header.stamp is the stamp of the joint_states sample this command answers (equal to the
# sample's stamp, so receivers can measure sensor -> command latency); frame_id is unused.
std_msgs/Header header
float64 effort
float64[] effort_next       # N*m: the controller's planned inputs for the rest of the sample period
                            # (fill_in), each acting `period` s after the one before it
float64 period              # s between those inputs (0 when there are none)
uint64 token                # the command_token of the newest supervisor/enable the sender holds
float64 act_delay           # s: effort acts at header.stamp + act_delay (on the plant's sample
                            # clock), or on arrival if that is later; 0 = on arrival
