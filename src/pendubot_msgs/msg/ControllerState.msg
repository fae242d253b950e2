# State of the pendubot controller, published once per control period.
# Angles follow docs/conventions.md: q1 from the downward vertical, q2 relative to link 1,
# state order x = [q1, q2, dq1, dq2], SI units and radians.

uint8 MODE_IDLE=0
uint8 MODE_SWINGUP=1
uint8 MODE_BALANCE=2
uint8 MODE_SUBOPTIMAL=3
uint8 MODE_EXCITATION=4
uint8 MODE_FAULT=5

std_msgs/Header header
uint8 mode_id
string mode                 # idle | swingup | balance | suboptimal | excitation | fault
string swingup_method       # pfl | energy
float64[4] x_setpoint       # the equilibrium being balanced / aimed at
float64 u_eq                # holding input of that equilibrium (plant input unit)
float64[4] x_hat            # estimated state
float64 energy              # total energy of x_hat, J (or plant units: V*s^2/s^2 for the thesis rig)
float64 energy_setpoint     # energy of x_setpoint
float64 energy_target       # what the energy swing-up aims at: energy_setpoint + margin + the
                            # learnt offset (energy_adapt); = energy_setpoint otherwise
float64[5] model_theta      # theta1..theta5 of the model in use: the plant file's, or the one
                            # the online re-identification adopted (model_adapt)
uint32 model_adaptations    # models adopted since the last reset (0: the plant file's)
float64 u                   # input applied, after saturation (plant input unit)
float64 u_unsaturated       # input the law asked for
float64 effort              # u in N*m (what was published on the command topic)
bool saturated
float64 period              # measured time since the previous step, s
float64 compute_time        # time spent in the step, s (sample in to command out)
float64[3] compute_stats    # p50, p99, max of compute_time over the last 1000 steps, s
uint32 jobs_pending         # heavy jobs (fits, designs, rebuilds) running off the loop
float64 latency             # receive time of the newest joint sample minus its stamp, s
uint64 step                 # control steps since start
