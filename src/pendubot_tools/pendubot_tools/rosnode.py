"""A short-lived rclpy node for command-line tools, and the names they take."""
import contextlib
import os
import time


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


#: a listing waits until discovery has found no new name for this long (s): a new
#: participant learns the others' endpoints in bursts, and an announcement it missed comes
#: again only with Fast DDS's next periodic announcement or heartbeat, 3 s on (at 2.5 s a
#: listing beside two rigs missed one sim's robot_description)
SETTLE_S = 3.5
#: the most a listing waits for that (s; the tools' ``--timeout``)
LIST_TIMEOUT = 10.0


def settled_names(node, listing, timeout: float = LIST_TIMEOUT, quiet: float = SETTLE_S) -> list:
    """``listing()`` (``node.get_topic_names_and_types`` or the like: (name, types) pairs)
    once discovery has settled, sorted: when no new name has come for ``quiet`` s, or
    ``timeout`` s after the start, whichever is first. A listing taken at once, or after a
    fixed second, misses what the new participant has not heard of yet (a whole rig's
    topics, of several in a domain)."""
    import rclpy
    start = time.monotonic()
    seen, grew = {name for name, _ in listing()}, start
    while True:
        now = time.monotonic()
        if now - grew >= quiet or now - start >= timeout:
            return sorted(listing())
        rclpy.spin_once(node, timeout_sec=0.05)
        names = {name for name, _ in listing()}
        if not names <= seen:
            seen |= names
            grew = time.monotonic()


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
