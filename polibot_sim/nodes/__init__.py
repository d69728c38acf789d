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



def declare_params(node, params: dict, *, defaults: dict | None = None, runtime=()) -> dict:
    """Declare each ``name: (default, description)`` of *params* on *node* and return the values.

    A ``None`` default is taken from *defaults* (values known only at start, e.g. from the robot config).
    Parameters are read-only unless named in *runtime*.  A float parameter accepts an integer on the
    command line (``-p rate:=2``) and comes back as a float; anything that is not a number raises
    :class:`~polibot_sim.errors.UserError` naming the parameter and the value.
    """
    from rcl_interfaces.msg import ParameterDescriptor

    from ..errors import UserError
    floats = set()
    for name, (default, desc) in params.items():
        if default is None:
            default = float((defaults or {})[name])
        if isinstance(default, float):
            floats.add(name)
        node.declare_parameter(name, default, ParameterDescriptor(
            description=desc, read_only=name not in runtime, dynamic_typing=isinstance(default, float)))
    p = {n: node.get_parameter(n).value for n in params}
    for n in floats:
        try:
            p[n] = float(p[n])
        except (TypeError, ValueError):
            raise UserError(f"parameter {n} = {p[n]!r}; expected a number") from None
    return p
