"""Inspection of recorded ROS 2 MCAP bags: streaming reader, info, metrics, plots, export,
comparison. Decoding uses the schemas stored in the bag, never the built message packages."""
