"""The launch files' one layer over ``graph_spec``: declare its launch arguments, and start
what ``graph_spec.launch_processes`` returns for their values, each process with the very
command line ``pendubot up`` gives it.

    # launch/sim.launch.py
    from pendubot_bringup.launch_actions import launch_description
    def generate_launch_description():
        return launch_description(rig=False)

A launch file that includes these under a namespace of its own (launch_ros's
``PushROSNamespace``, launch's ``ros_namespace``) puts the rig under it, nodes, recorder and
start-up sequence alike. Why ``ExecuteProcess`` and not launch_ros's ``Node``: docs/lab.md.

Needs the ``launch`` package of a ROS install (imported when called; ``pendubot up`` never
imports this module).
"""
from __future__ import annotations

from pendubot_bringup import graph_spec


def launch_description(rig: bool):
    """The LaunchDescription of the sim's (rig false) or the rig's launch file."""
    from launch import LaunchDescription
    from launch.actions import DeclareLaunchArgument, OpaqueFunction

    declared = graph_spec.launch_arguments(rig)

    def processes(context):
        from launch.actions import ExecuteProcess
        values = {name: context.launch_configurations[name] for name, *_ in declared}
        outer = context.launch_configurations.get('ros_namespace')
        return [ExecuteProcess(cmd=p.argv(), name=p.name, output='screen')
                for p in graph_spec.launch_processes(values, rig, outer_namespace=outer)]

    return LaunchDescription(
        [DeclareLaunchArgument(name, default_value=default, description=text,
                               **({'choices': list(choices)} if choices else {}))
         for name, default, text, choices in declared]
        + [OpaqueFunction(function=processes)])
