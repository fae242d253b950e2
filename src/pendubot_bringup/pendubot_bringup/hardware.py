"""The device part of a graph: ``driver`` (+ ``virtual_arduino`` or ``emulated_board`` when
there is no board) in
place of ``sim``, with the same supervisor and controller (docs/driver.md).

    from pendubot_bringup.hardware import add_device_args, start_device_graph
    add_device_args(parser)                        # --device sim|virtual|emulated|/dev/ttyX
    start_device_graph(graph, args.device, args.plant, args.target, args.setpoints,
                       controller_params=..., supervisor_params=...)

The graph itself is ``graph_spec.rig_graph``'s (the driver is activated through its
``auto_activate`` parameter). No rclpy here.
"""
from __future__ import annotations

import os
from typing import Mapping, Optional, Sequence

from pendubot_bringup.graph import Graph, start_spec
from pendubot_bringup.graph_spec import BOARD_STANDINS, DEFAULT_VDEV_LINK as DEFAULT_LINK, rig_graph


def add_device_args(parser) -> None:
    """--device, --vdev-link, --vdev-arg for ``pendubot up`` / ``pendubot demo``."""
    parser.add_argument('--device', default='sim', metavar='sim|virtual|emulated|/dev/ttyX',
                        help='plant: the simulator (default), the virtual Arduino on a pty, '
                             'the firmware image in simavr on a pty (emulated), or the '
                             'serial device of the real board')
    parser.add_argument('--vdev-link', default=None, metavar='PATH',
                        help=f'symlink of the virtual or emulated board\'s pty (default: '
                             f'unique {DEFAULT_LINK}-XXXX)')
    parser.add_argument('--vdev-arg', action='append', default=[], metavar='ARG',
                        help='extra virtual_arduino / emulated_board argument (repeatable), '
                             'e.g. --vdev-arg=--corrupt=0.01')


def start_device_graph(graph: Graph, device: str, plant: str, target: str = 'top',
                       setpoints: Sequence[float] = (), driver_params: Optional[Mapping] = None,
                       controller_params: Optional[Mapping] = None,
                       supervisor_params: Optional[Mapping] = None,
                       vdev_link: Optional[str] = None,
                       vdev_args: Sequence[str] = (), namespace: str = '') -> Graph:
    """``device`` = 'virtual' (virtual_arduino + driver), 'emulated' (emulated_board +
    driver) or a serial path (driver only);
    then the supervisor and controller, as ``pendubot up`` starts them
    (``graph_spec.rig_graph``)."""
    if device == 'sim':
        raise ValueError("device 'sim': use start_sim_graph")
    spec = rig_graph(plant, target, device, namespace, setpoints, vdev_link=vdev_link,
                     vdev_args=vdev_args, params={
                         'driver': driver_params or {}, 'controller': controller_params or {},
                         'supervisor': supervisor_params or {}})
    return start_spec(graph, spec)


def cleanup_link(graph: Graph) -> None:
    """Remove a board stand-in's link left behind by a killed child (normally it removes
    it)."""
    for name, _ in BOARD_STANDINS.values():
        c = graph.children.get(name)
        if c is None:
            continue
        try:
            i = c.cmd.index('--link')
            link = c.cmd[i + 1]
            if os.path.islink(link) and not os.path.exists(link):
                os.unlink(link)
        except (ValueError, IndexError, OSError):
            pass
