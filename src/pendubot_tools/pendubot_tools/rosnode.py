"""A short-lived rclpy node for command-line tools."""
import contextlib
import os


@contextlib.contextmanager
def cli_node(name: str):
    """rclpy initialised, one node named ``name_<pid>``; torn down on exit."""
    import rclpy
    from rclpy.node import Node
    rclpy.init(args=None)
    node = Node(f'{name}_{os.getpid()}', start_parameter_services=False)
    try:
        yield node
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
