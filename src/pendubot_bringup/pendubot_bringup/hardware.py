"""The device part of a graph: ``driver`` (+ ``virtual_arduino`` when there is no board) in
place of ``sim``, with the same supervisor and controller (docs/driver.md).

    from pendubot_bringup.hardware import add_device_args, start_device_graph
    add_device_args(parser)                        # --device sim|virtual|/dev/ttyX, ...
    if args.device == 'sim':
        start_sim_graph(graph, ...)
    else:
        start_device_graph(graph, args.device, args.plant, args.target, args.setpoints,
                           controller_params=..., supervisor_params=...)

No rclpy here (the driver is activated through its ``auto_activate`` parameter).
"""
from __future__ import annotations

import os
import time
import uuid
from typing import Mapping, Optional, Sequence

from pendubot_bringup.graph import Graph, config_file, start_sim_graph

DEFAULT_LINK = '/tmp/pendubot-vdev'


def add_device_args(parser) -> None:
    """--device, --vdev-link, --vdev-arg for ``pendubot up`` / ``pendubot demo``."""
    parser.add_argument('--device', default='sim', metavar='sim|virtual|/dev/ttyX',
                        help='plant: the simulator (default), the virtual Arduino on a pty, '
                             'or the serial device of the real board')
    parser.add_argument('--vdev-link', default=None, metavar='PATH',
                        help=f'symlink of the virtual Arduino pty (default: unique '
                             f'{DEFAULT_LINK}-XXXX)')
    parser.add_argument('--vdev-arg', action='append', default=[], metavar='ARG',
                        help='extra virtual_arduino argument (repeatable), e.g. --vdev-arg=--corrupt=0.01')


def default_sample_rate(plant: str) -> int:
    """The rig's rate for this plant set (1/sample_period) when the device accepts it, else
    1000 Hz: the driver then publishes joint_states at the rate the sim would."""
    try:
        from pendubot_driver.link import check_config
        from pendubot_model import load_plant
        p = load_plant(plant)
        rate = int(round(1.0 / p.sample_period))
        if check_config(rate, 50, p.counts_per_rev) is None:
            return rate
    except Exception:  # noqa: BLE001
        pass
    return 1000


def start_virtual_arduino(graph: Graph, plant: str, link: Optional[str] = None,
                          extra_args: Sequence[str] = (), timeout: float = 10.0) -> str:
    """Start ``virtual_arduino --plant PLANT --link LINK`` as child ``virtual_arduino`` and
    wait until the link exists; returns the link path."""
    from pendubot_bringup.paths import find_executable
    link = link or f'{DEFAULT_LINK}-{uuid.uuid4().hex[:6]}'
    exe = find_executable('pendubot_sim', 'virtual_arduino')
    child = graph.start('virtual_arduino', [str(exe), '--plant', plant, '--link', link,
                                            *extra_args])
    deadline = time.time() + timeout
    while not os.path.exists(link):
        if child.poll() is not None or time.time() > deadline:
            raise RuntimeError(f'virtual_arduino did not create {link} '
                               f'(exit code {child.poll()}); {child.log_text()[-500:]}')
        time.sleep(0.02)
    return link


def start_driver(graph: Graph, port: str, plant: str,
                 params: Optional[Mapping] = None) -> None:
    """Start ``driver`` with config/driver.yaml (if any), plant and port, auto_activate on
    (configure + activate, retried until the device answers)."""
    p = {'port': port, 'plant': plant, 'auto_activate': True,
         'sample_rate': default_sample_rate(plant)}
    p.update(params or {})
    graph.start_node('driver', 'pendubot_driver', 'driver', params_file=config_file('driver'),
                     params=p)


def start_device_graph(graph: Graph, device: str, plant: str, target: str = 'top',
                       setpoints: Sequence[float] = (), driver_params: Optional[Mapping] = None,
                       controller_params: Optional[Mapping] = None,
                       supervisor_params: Optional[Mapping] = None,
                       vdev_link: Optional[str] = None,
                       vdev_args: Sequence[str] = ()) -> Graph:
    """``device`` = 'virtual' (virtual_arduino + driver) or a serial path (driver only);
    then the supervisor and controller exactly as start_sim_graph starts them."""
    if device == 'sim':
        raise ValueError("device 'sim': use start_sim_graph")
    if device == 'virtual':
        port = start_virtual_arduino(graph, plant, vdev_link, vdev_args)
    else:
        port = device
    start_driver(graph, port, plant, driver_params)
    start_sim_graph(graph, plant, target, setpoints, controller_params=controller_params,
                    supervisor_params=supervisor_params, nodes=('supervisor', 'controller'))
    return graph


def cleanup_link(graph: Graph) -> None:
    """Remove a virtual Arduino link left behind by a killed child (normally it removes it)."""
    c = graph.children.get('virtual_arduino')
    if c is None:
        return
    try:
        i = c.cmd.index('--link')
        link = c.cmd[i + 1]
        if os.path.islink(link) and not os.path.exists(link):
            os.unlink(link)
    except (ValueError, IndexError, OSError):
        pass
