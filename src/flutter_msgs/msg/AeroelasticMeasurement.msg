# One noisy measurement of the typical section, published by the plant every step.
# Sign conventions: plunge h positive down, pitch alpha positive nose up,
# flap beta positive trailing edge down.

# header.stamp: simulation time of the sample (lock-step: /clock time; real-time: wall clock).
std_msgs/Header header
# Plant step counter k (0 at the scenario start); a command answering this sample echoes it.
uint64 step
# Plunge displacement over semichord, h/b (dimensionless), measurement noise included.
float64 plunge
# Pitch angle alpha about the elastic axis (rad, nose up), measurement noise included.
float64 pitch
# Flap deflection beta about the hinge (rad, trailing edge down), measurement noise included.
float64 flap
