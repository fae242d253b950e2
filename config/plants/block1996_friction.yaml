# Block 1996 energy-method parameters PLUS joint friction. The thesis could not identify
# friction (App. A, sec. 4.2-4.3: "friction in the Pendubot system is low"), so the friction
# values below are ASSUMPTIONS chosen small (shoulder Coulomb ~0.05 N*m, elbow ~2.4 mN*m),
# for testing controllers against unmodelled friction. Units are native (volts):
# fv in V*s/rad, fc in V; multiply by input_gain for N*m.
name: block1996_friction
source: "Block 1996 thesis, Table 4.1 energy method; friction values assumed (not in any seed)"
convention: horizontal
conversion: >
  As block1996_energy.yaml. Friction F_i = fv_i dq_i + fc_i tanh(dq_i / eps) is
  convention-independent (joint velocities have the same sign in both conventions).
input_unit: V
input_gain: 0.48072
u_max: 10.0
lumped:
  length_unit: in
  gravity: 386.0
  theta1: 0.0799
  theta2: 0.0244
  theta3: 0.0205
  theta4: 0.0107
  theta5: 0.0027
friction:
  fv: [0.010, 0.0010]       # V*s/rad   (assumed)
  fc: [0.100, 0.0050]       # V         (assumed)
  eps: 0.01                 # rad/s, tanh band of the smoothed Coulomb term (assumed)
counts_per_rev: [4096, 4096]
sample_period: 0.005
link_lengths: [0.2032, 0.3556]
assumed: [fv, fc, friction_eps]
