# Karpel (1981) three-DOF section with a trailing-edge flap (physics-notes, reference flutter case).
# Non-dimensional except omega_alpha [rad/s] and semichord [m]; a, a_f in semichords.
# omega_h = 50 rad/s, omega_beta = 300 rad/s; hinge at c = a + a_f = 0.6 semichords aft of mid-chord.
description: Karpel (1981) 3-DOF section; exact-Theodorsen flutter U_f/(b omega_alpha) = 3.017, omega_f/omega_alpha = 0.706
structure:
  mu: 40.0
  a: -0.4
  a_f: 1.0
  x_alpha: 0.2
  x_beta: -0.025
  r_alpha2: 0.25
  r_beta2: 0.00625
  omega_h_over_alpha: 0.5
  omega_beta_over_alpha: 3.0
  omega_alpha: 100.0
  semichord: 1.0
