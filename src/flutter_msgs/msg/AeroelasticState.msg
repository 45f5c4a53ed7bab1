# The plant's true (noise-free) state at one step, for recording and analysis.

# header.stamp: simulation time of the sample, as in AeroelasticMeasurement.
std_msgs/Header header
# Plant step counter k.
uint64 step
# Structural state x_s = [h/b, alpha (rad), beta (rad), dh/dtau / b, dalpha/dtau, dbeta/dtau],
# rates with respect to the non-dimensional time tau = omega_alpha t.
float64[] structural_state
# Aerodynamic ROM state x_a (realization-dependent, dimensionless).
float64[] aero_state
# Lift coefficient (positive up, reference chord 2b).
float64 cl
# Pitching-moment coefficient about the elastic axis (positive nose up, reference chord 2b).
float64 cm
# Generalized force coefficient of the flap mode (for the plain flap the hinge moment,
# positive trailing edge down, reference chord 2b).
float64 c_beta
# Non-dimensional airspeed v* = U / (b omega_alpha sqrt(mu)).
float64 reduced_velocity
