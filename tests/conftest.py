"""Test configuration shared by every test module.

The numerical packages are imported from source (no ROS needed); the built flutter_msgs is
added when the workspace has been built.
"""
import glob
import os
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
for path in (os.path.join(ROOT, "src", "flutter_sim"), os.path.join(ROOT, "src", "flutter_controller")):
    if path not in sys.path:
        sys.path.insert(0, path)
for path in glob.glob(os.path.join(ROOT, "ros_ws", "install", "flutter_msgs", "lib", "python3*", "site-packages")):
    if path not in sys.path:
        sys.path.append(path)
