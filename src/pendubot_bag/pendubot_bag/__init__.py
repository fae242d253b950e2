"""Bag tooling for the pendubot project: record, play, inspect and reindex
rosbag2-compatible MCAP bags without rosbag2 (see docs/bags.md).

The pure modules (schema, qos, writer, reader, info) need no ROS graph; the
recorder and player use rclpy.
"""

from .reader import BagReader, read_arrays, read_messages, read_raw, reindex  # noqa: F401
from .writer import BagWriter  # noqa: F401

__all__ = ['BagReader', 'BagWriter', 'read_messages', 'read_raw', 'read_arrays', 'reindex']
