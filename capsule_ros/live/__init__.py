"""Live views of a running ROS graph: ``capsule-ros foxglove``.

:func:`~capsule_ros.live.foxglove_bridge.serve` runs a Foxglove WebSocket server
that bridges the graph's topics (raw CDR, ``ros2msg`` schemas as the recorder
writes them); see docs/foxglove.md.  Importing this package needs no ROS (the
command line reads the defaults here); ``foxglove_bridge`` needs rclpy.
"""
from __future__ import annotations

from typing import Any

from ..sim.contract import FOXGLOVE_BRIDGE_NODE

__all__ = ['DEFAULT_HOST', 'DEFAULT_PORT', 'NODE_NAME', 'BridgeError', 'FoxgloveBridge',
           'check_host', 'check_port', 'check_topics', 'serve']

#: the rclpy node of ``capsule-ros foxglove``
NODE_NAME = FOXGLOVE_BRIDGE_NODE
#: loopback only unless the user names another address
DEFAULT_HOST = '127.0.0.1'
#: the port the Foxglove app proposes for a Foxglove WebSocket connection
DEFAULT_PORT = 8765


def __getattr__(name: str) -> Any:  # the rclpy part, imported when first used
    if name in __all__:
        from . import foxglove_bridge
        return getattr(foxglove_bridge, name)
    raise AttributeError(f'module {__name__!r} has no attribute {name!r}')
