# Flap command beta_c sent by a controller in answer to one measurement.
# The plant applies it (through the hinge spring, hinge moment K_beta (beta - beta_c)) from the
# step after the measurement it answers, held constant over one sample (zero-order hold).

# header.stamp: the time the controller produced the command.
std_msgs/Header header
# The AeroelasticMeasurement.step this command answers.
uint64 step
# Commanded flap angle beta_c (rad, trailing edge down).
float64 flap_angle
# Name of the controller that produced the command (e.g. "lqg", "none").
string controller
