"""The plant's URDF on ``robot_description``, as robot_state_publisher publishes it.

std_msgs/String, reliable, transient-local, depth 1 (qos.DESCRIPTION): RViz's RobotModel
display, Foxglove or any late subscriber with transient-local durability gets it whenever it
joins. The name is relative, so a namespaced rig publishes ``/NS/robot_description``. A plant
node (sim, driver) adds PARAMETER to its table and calls publish_robot_description once.
"""
from __future__ import annotations

from typing import Union

from pendubot_model import Plant, load_plant
from pendubot_model.urdf import urdf

from . import qos
from .params import ParamSpec

TOPIC = 'robot_description'
PARAMETER = ParamSpec('publish_robot_description', True, 'bool',
                      "publish the plant's URDF on robot_description (std_msgs/String, "
                      'transient-local) for RViz, robot_state_publisher, Foxglove',
                      read_only=True)


def publish_robot_description(node, plant: Union[Plant, str]):
    """Publish urdf(plant) once on robot_description if the node's publish_robot_description
    parameter is true. plant: a Plant, or a plant name or path ('' = none: nothing is
    published; a plant that does not load is logged and skipped). Returns the publisher, which
    the node keeps alive, or None."""
    from std_msgs.msg import String

    if not node.get_parameter(PARAMETER.name).value or plant == '':
        return None
    try:
        text = urdf(plant if isinstance(plant, Plant) else load_plant(plant))
    except (OSError, ValueError) as exc:
        node.get_logger().warn(f'no robot_description: {exc}')
        return None
    pub = node.create_publisher(String, TOPIC, qos.DESCRIPTION)
    pub.publish(String(data=text))
    return pub

