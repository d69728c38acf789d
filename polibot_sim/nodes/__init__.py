"""ROS 2 nodes (rclpy): ``simulator`` (POLIBOT's hardware interface on the twin)."""
