"""MCAP logs: ROS 2 / Foxglove schemas, recording sim runs, replaying real and simulated logs."""
