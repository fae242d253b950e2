# Block 1996 thesis, sec. 4.1: AutoCAD solid model (Table 4.1 column 1; sec. 4.1 prints more digits).
name: block1996_solid
source: "Block 1996 thesis, sec. 4.1 (CAD solid model; amplifier 1.2 A/V and K_T = 0.4006 N*m/A folded in)"
convention: horizontal
conversion: >
  q1 from the horizontal -> project q1 = q1_thesis + pi/2; thetas unchanged (see
  block1996_energy.yaml); theta4/theta5 per inch with g = 386 in/s^2 -> per metre, 9.8044 m/s^2.
input_unit: V
input_gain: 0.48072
u_max: 10.0
lumped:
  length_unit: in
  gravity: 386.0
  theta1: 0.089252
  theta2: 0.027630
  theta3: 0.023502
  theta4: 0.011204
  theta5: 0.002938
counts_per_rev: [4096, 4096]
sample_period: 0.005
link_lengths: [0.2032, 0.3556]
assumed: []
