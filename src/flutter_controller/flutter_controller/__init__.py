"""Flutter-suppression controllers: LQG design, the controller interface, built-in
controllers, the controller ROS 2 node, and the project's command-line interface.

Layering: flutter_controller imports flutter_sim (and flutter_msgs), never the reverse.
"""
