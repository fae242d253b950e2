# Block, "Mechanical Design and Control of the Pendubot", M.S. thesis, UIUC 1996.
# Energy-equation least-squares identification (sec. 4.2, step input v = 2.5 V), Table 4.1.
# This is the parameter set the thesis uses for its control design (ch. 6).
name: block1996_energy
source: "Block 1996 thesis, sec. 4.2 and Table 4.1 (energy equation method)"
convention: horizontal
conversion: >
  Thesis q1 is measured from the horizontal (down = -pi/2); project q1 = q1_thesis + pi/2.
  theta1..theta5 need no change: the thesis g(q) uses cos(q1_thesis) = sin(q1).
  theta4/theta5 are given per inch with g = 386 in/s^2 and converted to per metre
  (x 39.37) with g = 386 * 0.0254 = 9.8044 m/s^2 (the thesis's own 0.42126, 0.10630 V*s^2/m).
  Thesis state order [q1, dq1, q2, dq2] -> project [q1, q2, dq1, dq2].
input_unit: V               # volts to the amplifier; the thetas include amplifier + motor gain
input_gain: 0.48072         # N*m per V = 1.2 A/V (amplifier, ch. 2) * 0.4006 N*m/A (motor, 4.1)
u_max: 10.0                 # V, DAC limit (ch. 7: "10 volts being the maximum DAC output")
lumped:
  length_unit: in
  gravity: 386.0            # in/s^2
  theta1: 0.0799            # V*s^2
  theta2: 0.0244            # V*s^2
  theta3: 0.0205            # V*s^2
  theta4: 0.0107            # V*s^2/in
  theta5: 0.0027            # V*s^2/in
counts_per_rev: [4096, 4096]  # BEI 1024-count encoders in x4 quadrature (ch. 2)
sample_period: 0.005        # s (ch. 2; 1 ms achievable)
link_lengths: [0.2032, 0.3556]  # 8 in and 14 in (ch. 2)
assumed: []
