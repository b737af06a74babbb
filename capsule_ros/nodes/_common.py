"""Small pieces every capsule_ros node shares: environment, start-up and a clean exit."""
from __future__ import annotations

import os
import sys
from typing import Callable, Sequence

__all__ = ['prepare_environment', 'run_node']


def prepare_environment() -> None:
    """Defaults the PyPI ROS wheels leave unset.

    ``AMENT_PREFIX_PATH`` falls back to this environment's prefix (where the
    wheels and a pip install of capsule_ros put ``share/``), so that the ament
    index and ``get_package_share_directory`` work without sourcing a setup file.
    """
    if not os.environ.get('AMENT_PREFIX_PATH'):
        os.environ['AMENT_PREFIX_PATH'] = sys.prefix


def run_node(factory: Callable[[], 'object'], args: Sequence[str] | None = None,
             executor_factory: Callable[[], 'object'] | None = None) -> int:
    """Init rclpy, spin the node made by ``factory`` until Ctrl-C/SIGTERM, exit cleanly.

    The order matters with these wheels: the executor is shut down and the
    node destroyed before ``rclpy.shutdown()``, or the process aborts at exit.
    Returns a process exit code (2 when the node refused its configuration).
    """
    prepare_environment()
    import rclpy
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor

    rclpy.init(args=list(args) if args is not None else sys.argv)
    node = None
    executor = executor_factory() if executor_factory else SingleThreadedExecutor()
    code = 0
    try:
        node = factory()
        executor.add_node(node)
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except ValueError as exc:  # a refused configuration: say it, no traceback
        print(f'[capsule_ros] {exc}', file=sys.stderr)
        code = 2
    finally:
        close = getattr(node, 'close', None)
        if callable(close):
            close()
        executor.shutdown()
        if node is not None:
            node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
    return code
