"""ROS plumbing shared by the pendubot node processes."""
from .spin import make_executor, run_node, spin_for

__all__ = ["make_executor", "run_node", "spin_for"]
