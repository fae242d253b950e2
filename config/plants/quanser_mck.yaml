# Ordaz-Oliver, Santos-Sanchez, Lopez-Morales, OCAM 2011: Quanser Mechatronics Control Kit
# (M-1) pendubot, sec. 4.1.
name: quanser_mck
source: "Ordaz-Oliver et al., OCAM 2011, sec. 4.1-4.3 (a1..a5, g = 9.81, torque saturation +-9.5)"
convention: horizontal
conversion: >
  x1 from the x axis (down = (-pi/2, 0), top = (pi/2, 0)); project q1 = x1 + pi/2.
  a1..a5 -> theta1..theta5 unchanged. a4, a5 do NOT include g: Table I writes a4 g cos(x1)
  and a5 = m2 lc2 = 0.0065 kg*m is a plausible first moment (with g folded in, lc2 would be
  ~1.5 m). The paper's a4 line reads "m1 lc1 + m2 l1 lc2" (extraction/typo) - it is
  m1 lc1 + m2 l1. Tables I-V typos (d11 lacks 2 a3 cos x2; det D sign) are not used: the
  model is derived, see pendubot_model.dynamics.
input_unit: "N*m"
input_gain: 1.0
# The paper says "torque saturation is employed at +-9.5 Nm". Taken as printed (N*m), but it
# is implausible for a 24 V / 2.1 A Pittman drive (a4 g = 0.18 N*m holds link 1 level); it is
# likely the +-10 V DAC command with margin. Treat the limit as effectively non-binding.
u_max: 9.5
lumped:
  gravity: 9.81
  theta1: 0.0022            # N*m*s^2
  theta2: 0.00101
  theta3: 0.0008
  theta4: 0.0182            # kg*m
  theta5: 0.0065
counts_per_rev: [4000, 4000]  # 1000 cnt/rev Pittman encoder, x4 assumed; elbow assumed equal
sample_period: 0.005        # not stated in the paper (assumed)
# l1 = a3 / a5 = 0.123 m; l2 = 2 * lc2 with lc2 = 3 a2 / (4 a5) (uniform bar) = 0.233 m
link_lengths: [0.123, 0.233]
assumed: [u_max, counts_per_rev, sample_period, link_lengths]
