"""ROS plumbing shared by the pendubot node processes."""
from .spin import destroy_under_deadline, exit_deadline, make_executor, run_node, spin_for

__all__ = ["destroy_under_deadline", "exit_deadline", "make_executor", "run_node", "spin_for"]
