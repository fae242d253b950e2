"""A short-lived rclpy node for command-line tools, and the names they take."""
import contextlib
import os


def add_namespace_arg(parser, short: bool = True) -> None:
    """``-n/--namespace NS`` (``short`` false: only the long form, where ``-n`` already
    means something): relative names given to the tool resolve under /NS (a rig of several
    in one domain); full names (``/rig1/controller``) need none."""
    parser.add_argument(*(('-n',) if short else ()), '--namespace', default='', metavar='NS',
                        help="the rig's namespace: relative names resolve under /NS")


def full_name(name: str, namespace: str = '') -> str:
    """A name as given to a tool, made absolute (``graph_spec.resolve``; ValueError for a
    namespace ROS refuses)."""
    from pendubot_bringup.graph_spec import resolve
    return resolve(name, namespace)


def under(name: str, namespace: str = '') -> bool:
    """Whether a graph name lies in the namespace ('' = every name)."""
    from pendubot_bringup.graph_spec import namespace_of
    ns = namespace_of(namespace)
    return not ns or name.startswith(ns + '/')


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
