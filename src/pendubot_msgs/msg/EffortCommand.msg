# Shoulder torque command, N*m (REP-103). The elbow is unactuated.
# header.stamp is the stamp of the joint_states sample this command answers (equal to the
# sample's stamp, so receivers can measure sensor -> command latency); frame_id is unused.
std_msgs/Header header
float64 effort
