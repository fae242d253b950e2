"""The QoS profiles of the command path, in one place (docs/interfaces.md).

- ``SENSOR``: joint_states readers in the loop. Best effort, keep the last 5: compatible
  with reliable and best-effort publishers, and a late sample is worth nothing to a loop.
- ``COMMAND``: effort_command, controller/state, supervisor/status. Reliable, depth 10.
- ``ENABLE``: supervisor/enable. Reliable and transient-local, depth 1: a plant that starts
  (or reconnects) after the supervisor gets the newest enable at once.
- ``DESCRIPTION``: robot_description, as robot_state_publisher publishes it: the same latched
  profile, so a viewer that joins later gets the URDF.
"""
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

SENSOR = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=5,
                    reliability=ReliabilityPolicy.BEST_EFFORT)
COMMAND = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                     reliability=ReliabilityPolicy.RELIABLE)
ENABLE = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                    reliability=ReliabilityPolicy.RELIABLE,
                    durability=DurabilityPolicy.TRANSIENT_LOCAL)
DESCRIPTION = ENABLE
