"""ROS plumbing shared by the pendubot node processes."""
from .spin import exit_deadline, make_executor, run_node, spin_for

__all__ = ["exit_deadline", "make_executor", "run_node", "spin_for"]
