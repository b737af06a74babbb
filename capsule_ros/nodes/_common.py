"""Small pieces every capsule_ros node shares: environment, start-up, a clean exit, stamps.

Parameters are declared with :func:`capsule_ros.nodes.params.declare`.
"""
from __future__ import annotations

import contextlib
import os
import sys
from typing import Any, Callable, Sequence

from ..dds import fastdds_profile
from ..validation import finite_float  # noqa: F401 - re-exported to the nodes

__all__ = ['prepare_environment', 'run_node', 'side_node', 'process_age', 'stamp_ns', 'ns_to_time',
           'finite_float']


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
    A node with a ``spin_with(executor)`` method spins itself (e.g. throttled);
    one with ``exit_code`` (set when it decides to stop) gives the exit code.
    Returns a process exit code (2 when the node refused its configuration).
    """
    prepare_environment()
    import rclpy
    from rclpy._rclpy_pybind11 import RCLError
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor

    profile = contextlib.ExitStack()    # Fast DDS reads it when the first node is made
    profile.enter_context(fastdds_profile())
    node = None
    code = 0
    try:
        rclpy.init(args=list(args) if args is not None else sys.argv)
        executor = executor_factory() if executor_factory else SingleThreadedExecutor()
    except BaseException:
        profile.close()
        raise
    try:
        try:
            node = factory()
        finally:
            profile.close()
        executor.add_node(node)
        spin_with = getattr(node, 'spin_with', None)
        if callable(spin_with):
            spin_with(executor)
        else:
            executor.spin()
        code = int(getattr(node, 'exit_code', 0) or 0)
    except (KeyboardInterrupt, ExternalShutdownException):
        code = int(getattr(node, 'exit_code', 0) or 0)
    except (RCLError, RuntimeError):
        # the context was shut down (a signal) while the executor was waiting, or while it took a
        # message (rclpy: "Unable to convert call argument '0' to Python object"): a clean exit
        if rclpy.ok():
            raise
        code = int(getattr(node, 'exit_code', 0) or 0)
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


def side_node(node: Any, suffix: str) -> Any:
    """A node beside ``node`` (same context and namespace) that no executor spins.

    Its subscriptions are taken by a thread of the owner (``handle.take_message``),
    so nothing wakes up an executor per message: rclpy's executor costs far more
    per wake-up than a take costs per message (benchmarks/RESULTS-recorder.md).
    """
    from rclpy.node import Node
    return Node(f'{node.get_name()}_{suffix}', namespace=node.get_namespace(), context=node.context,
                use_global_arguments=False, enable_rosout=False, start_parameter_services=False)


def process_age() -> float | None:
    """Seconds since this process started (Linux ``/proc``; None elsewhere), for start-up timings."""
    try:
        with open('/proc/self/stat') as f:
            start_ticks = int(f.read().rsplit(')', 1)[1].split()[19])
        with open('/proc/uptime') as f:
            uptime = float(f.read().split()[0])
        return uptime - start_ticks / os.sysconf('SC_CLK_TCK')
    except (OSError, ValueError, IndexError):
        return None


def stamp_ns(stamp: Any) -> int:
    """builtin_interfaces/Time -> integer nanoseconds."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def ns_to_time(ns: int, out: Any) -> Any:
    """Write integer nanoseconds into a builtin_interfaces/Time ``out`` (returned)."""
    sec, nsec = divmod(int(ns), 1_000_000_000)
    out.sec = sec
    out.nanosec = nsec
    return out
