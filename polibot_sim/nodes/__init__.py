"""ROS 2 nodes (rclpy), thin adapters over the core: ``simulator``, ``replay`` and ``validator``."""


def close_node(node) -> None:
    """Destroy *node* and shut rclpy down; a KeyboardInterrupt that arrives during the clean-up (a
    SIGINT delivered while rclpy tears down, after the first one was handled) must not turn an orderly
    exit into death by signal."""
    import rclpy
    try:
        if node is not None:
            node.destroy_node()
        if rclpy.ok():
            rclpy.try_shutdown()
    except KeyboardInterrupt:
        pass

