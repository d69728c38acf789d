"""ROS 2 nodes of the POLIBOT twin (run with `ros2 run polibot_sim <node>`)."""
