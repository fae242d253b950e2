# Block 1996 thesis, sec. 4.3: simulation-error minimisation (input 0.5 sin(7.7 t) V), Table 4.1.
name: block1996_minimization
source: "Block 1996 thesis, sec. 4.3 and Table 4.1 (constrained minimisation method)"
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
  theta1: 0.09242
  theta2: 0.0247
  theta3: 0.0214
  theta4: 0.01184
  theta5: 0.00254
counts_per_rev: [4096, 4096]
sample_period: 0.005
link_lengths: [0.2032, 0.3556]
assumed: []
