"""The ``pendubot`` command: one entry point for the project's tools.

On a stock ROS 2 install ``ros2 run`` / ``ros2 launch`` / ``ros2 param`` / ``ros2 bag`` do the
same jobs; on a pip-only machine these subcommands use the same ROS mechanisms (the nodes'
executables with ``--ros-args``, parameter services, topics, rosbag2-layout MCAP).
Each subcommand lives in its own module exposing ``main(argv)``; it is imported only when used.
"""
import importlib
import sys
import warnings

COMMANDS = {
    'design': ('pendubot_tools.design_cli', 'compute balance gains at an equilibrium'),
    'up': ('pendubot_bringup.up', 'start the node graph (sim or rig) as separate processes'),
    'demo': ('pendubot_tools.demo', 'the main job: swing up, balance, cycle setpoints, bag + plot'),
    'run': ('pendubot_tools.run', 'run one node executable, like `ros2 run PKG EXE`'),
    'param': ('pendubot_tools.param_cli', 'get/set/list parameters over the parameter services'),
    'topic': ('pendubot_tools.topic_cli', 'list / echo / hz of topics'),
    'service': ('pendubot_tools.service_cli', 'call the pendubot services (arm, mode, setpoint, reset)'),
    'bag': ('pendubot_bag.cli', 'record / play / info / reindex rosbag2-layout MCAP bags'),
    'plot': ('pendubot_tools.plot', 'plot a run from a bag'),
    'identify': ('pendubot_tools.identify_cli', 'fit theta1..theta5 (and friction) from a bag'),
    'bench': ('pendubot_tools.bench', 'benchmarks: loop, sim, cpu, quality, robustness, timing'),
    'view': ('pendubot_bringup.view', 'a live view for Foxglove (WebSocket server): the arm in 3D, plots'),
    'urdf': ('pendubot_tools.urdf_cli', 'a plant\'s URDF, for RViz, robot_state_publisher, Foxglove'),
}


def usage() -> str:
    lines = ['usage: pendubot COMMAND [ARGS...]', '', 'commands:']
    lines += [f'  {name:<10} {help_}' for name, (_, help_) in COMMANDS.items()]
    lines += ['', "`pendubot COMMAND --help` for a command's options."]
    return '\n'.join(lines)


def _warning_line(message, category, filename, lineno, file=None, line=None):
    """A warning at the command line is one line for the user, not a source location."""
    return f'pendubot: warning: {message}\n'


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    warnings.formatwarning = _warning_line
    if not argv or argv[0] in ('-h', '--help', 'help'):
        print(usage())
        return 0
    name, rest = argv[0], argv[1:]
    if name not in COMMANDS:
        print(f'pendubot: unknown command {name!r}\n\n{usage()}', file=sys.stderr)
        return 2
    module = importlib.import_module(COMMANDS[name][0])
    return int(module.main(rest) or 0)


if __name__ == '__main__':
    sys.exit(main())
