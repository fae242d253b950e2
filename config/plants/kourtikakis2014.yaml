# Kourtikakis, Kapellakis, Fasoulas, Sfakiotakis, "An Embedded Controller for the Pendubot".
name: kourtikakis2014
source: "Kourtikakis et al., embedded pendubot controller, sec. II (eqs. 2-5) and IV-B (a1..a5)"
convention: horizontal
conversion: >
  theta1 is measured from the x axis (down = -pi/2), theta2 relative; project
  q1 = theta1 + pi/2. a1..a5 map to theta1..theta5 unchanged (G uses cos(theta1) = sin(q1));
  a4, a5 are masses*lengths (kg*m, the paper's "N s^2"), multiplied by g in G (eq. 4).
  The paper's eq. (5) a5 = m1 l2 is a typo for m2 l2. State order [th1, th2, dth1, dth2]
  already matches the project's.
  gravity: not printed; 9.81 assumed. Any g in [9.80, 9.81] reproduces the published gains K~
  to < 0.1 % (tests/test_design.py); a1..a5 are printed to 2-3 digits, so the gains' 4th digit
  cannot pin g down.
input_unit: "N*m"           # model in joint torque; the firmware sends v = u / (kt ka) (eq. 16)
input_gain: 1.0
# u_max: the +-10 V command at ka = 1.25 A/V would ask 12.5 A, but the TRM 10/100 amplifier
# delivers at most 10 A, so the torque limit is 10 A * kt (0.141 N*m/A) = 1.41 N*m
# (below the motor's 2.05 N*m stall rating). v = 1.41 / (0.141 * 1.25) = 8 V.
u_max: 1.41
lumped:
  gravity: 9.81
  theta1: 0.0049            # N*m*s^2
  theta2: 0.0019
  theta3: 0.0024
  theta4: 0.0308            # kg*m
  theta5: 0.0131
counts_per_rev: [8192, 4096]  # 2048 cpr (shoulder, CUI AMT-103) and 1024 cpr (elbow) x4
sample_period: 0.0008       # 1.25 kHz control loop
link_lengths: [0.180, 0.220]
assumed: [gravity, u_max]
