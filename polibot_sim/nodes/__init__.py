"""ROS 2 nodes (rclpy), thin adapters over the core: ``simulator``, ``replay`` and ``validator``."""
import signal as _signal
import sys
from pathlib import Path


class _Stop:
    """A shutdown request from SIGINT or SIGTERM, handled by the node's own loop (see :func:`init_ros`)."""

    def __init__(self):
        self.signal: int | None = None  # the signal that asked for the shutdown; None while none came
        self._previous: dict = {}

    def _on_signal(self, signum, _frame) -> None:
        if self.signal is not None:  # asked twice: a third signal kills at once (a node stuck in its clean-up)
            for sig in self._previous:
                _signal.signal(sig, _signal.SIG_DFL)
        self.signal = signum

    def install(self) -> None:
        """Handle SIGINT and SIGTERM here (again: a request that came meanwhile is kept)."""
        for sig in (_signal.SIGINT, _signal.SIGTERM):
            previous = _signal.signal(sig, self._on_signal)
            self._previous.setdefault(sig, previous)

    def restore(self) -> None:
        for sig, handler in self._previous.items():
            _signal.signal(sig, handler)
        self._previous.clear()
        self.signal = None


STOP = _Stop()


def init_ros(argv=None) -> None:
    """``rclpy.init`` with the nodes' own SIGINT/SIGTERM handling.

    rclpy's default handler shuts the context down from its signal thread *and* chains to Python's, which
    raises KeyboardInterrupt wherever the main thread is at that moment: in a publish on the context just shut
    down, inside the ``except`` clause of the ExternalShutdownException the same signal caused, or during the
    clean-up, so a SIGINT ended in a traceback or in death by signal (exit -2) depending on which came first.
    Here a signal only records the request; the nodes' loops test :func:`running` between steps (their
    waits are at most 0.1 s), return, and :func:`close_node` then destroys the node and shuts rclpy down,
    in that order, on the main thread.  Run as ``python -m polibot_sim.nodes.NAME``, a node installs the
    handler before its (seconds-long) imports, so a SIGINT that comes that early is a request too; the same
    imports before a console script's ``main`` are not covered (Python's default: KeyboardInterrupt).
    """
    import rclpy
    from rclpy.signals import SignalHandlerOptions
    from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
    RCLError = _rclpy.RCLError
    STOP.install()  # before rclpy.init: a signal during DDS start-up is a request like any other
    args = argv if argv is not None else sys.argv
    try:
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    except RCLError as exc:  # e.g. '-p name:=' with no value: one line, exit 2
        STOP.restore()
        name = Path(args[0]).stem if args else "node"
        print(f"{name}: bad --ros-args: {exc}".splitlines()[0], file=sys.stderr)
        sys.exit(2)


def running() -> bool:
    """No shutdown was asked for (by a signal, or by anyone shutting the context down)."""
    import rclpy
    return STOP.signal is None and rclpy.ok()


def close_node(node) -> None:
    """Destroy *node*, shut rclpy down, and give the signals back their previous handlers."""
    import rclpy
    if node is not None:
        node.destroy_node()
    rclpy.try_shutdown()
    STOP.restore()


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
