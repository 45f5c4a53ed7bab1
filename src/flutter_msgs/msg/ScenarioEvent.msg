# A discrete event of the scenario, e.g. "start", "perturbation", "command_rejected",
# "missed_step", "end".

# header.stamp: simulation time at which the event happened.
std_msgs/Header header
# Event kind, one lower-case word (snake_case).
string kind
# Human-readable detail (may be empty); machine-readable values as key=value pairs.
string detail
