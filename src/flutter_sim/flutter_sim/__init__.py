"""Aeroelastic core of the flutter loop: typical section, flaps, unsteady aerodynamics,
reduced-order model, flutter analysis, and the plant and recorder ROS 2 nodes.

The numerical modules import numpy/scipy/control only; ROS is imported only by the node
modules (``*_node.py``) and the ROS runtime helpers.
"""
