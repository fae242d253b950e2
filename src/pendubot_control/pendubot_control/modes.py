"""The controller's modes and their ids: the one home of both (pure; no ROS).

The ids are the ``MODE_*`` constants of pendubot_msgs/ControllerState (a test checks that
they agree); ``fault`` is reported by the graph, never entered by the controller.
"""
from __future__ import annotations

MODE_IDS = {"idle": 0, "swingup": 1, "balance": 2, "suboptimal": 3, "excitation": 4,
            "fault": 5}

# the modes the controller can be put in (start_mode, set_mode)
MODES = tuple(m for m in MODE_IDS if m != "fault")
