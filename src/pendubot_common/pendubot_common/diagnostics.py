"""The name a node's status carries on the global /diagnostics."""


def status_name(node) -> str:
    """The node's fully qualified name without the leading '/': ``sim`` alone, ``rig1/sim``
    for the sim of the rig in namespace /rig1, so that several rigs' statuses on the one
    /diagnostics topic stay apart."""
    return node.get_fully_qualified_name().lstrip('/')
