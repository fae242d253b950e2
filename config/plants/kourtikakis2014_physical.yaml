# Physical-parameter description exercising the `physical:` loader: the Kourtikakis rig
# modelled as two uniform aluminium bars (2700 kg/m^3, 5 mm x 40 mm section, L1 = 180 mm,
# L2 = 220 mm), hub masses neglected; link 1's centre of mass placed slightly outboard of
# mid-length (elbow bearing housing). The resulting lumped parameters are close to the
# paper's identified a1..a5 (a1 0.00503 vs 0.0049, a2 0.00192 vs 0.0019, a3 0.00235 vs
# 0.0024, a4 0.0308 vs 0.0308, a5 0.01307 vs 0.0131).
name: kourtikakis2014_physical
source: "geometry from Kourtikakis et al. sec. III; masses/inertias computed (assumed uniform bars)"
convention: down_vertical
conversion: "physical parameters are convention-free; Block eq. (3.5) gives theta1..theta5"
input_unit: "N*m"
input_gain: 1.0
u_max: 1.41
physical:
  gravity: 9.81
  m1: 0.0972                # kg, 0.18 * 0.04 * 0.005 * 2700
  l1: 0.180                 # m
  lc1: 0.097                # m, outboard of 0.09 due to the elbow bearing (assumed)
  I1: 0.000262              # kg*m^2, m1 L1^2 / 12
  m2: 0.1188                # kg, 0.22 * 0.04 * 0.005 * 2700
  l2: 0.220
  lc2: 0.110
  I2: 0.000479              # kg*m^2, m2 L2^2 / 12
counts_per_rev: [8192, 4096]
sample_period: 0.0008
assumed: [physical, u_max]
