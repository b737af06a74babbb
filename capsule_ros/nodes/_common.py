"""Small pieces every capsule_ros node shares: environment, start-up, a clean exit, stamps.

Parameters are declared with :func:`capsule_ros.nodes.params.declare`.
"""
from __future__ import annotations

import os
import sys
import tempfile
from typing import Any, Callable, Sequence

from ..validation import finite_float  # noqa: F401 - re-exported to the nodes

__all__ = ['prepare_environment', 'run_node', 'side_node', 'process_age', 'stamp_ns', 'ns_to_time',
           'finite_float', 'FASTDDS_PROFILE']

#: Fast DDS profile of every capsule_ros node process (unless the user gives one with
#: ``FASTRTPS_DEFAULT_PROFILES_FILE``).  Reliable writers send a heartbeat ("what I sent so far")
#: every 50 ms instead of Fast DDS's default 3 s.  A sample that the shared-memory transport
#: dropped (a reader's port full while its process had no CPU) is re-sent only after the reader
#: learns of it from a heartbeat; small messages (/clock, capsule/pitch) carry none piggybacked,
#: so with the default such a drop stalled a topic for up to 3 s and with it the recorder's
#: progress and the simulator (benchmarks/RESULTS-nodes.md).  QoS (reliability, durability,
#: history) still comes from ROS, so every default client matches as before.
FASTDDS_PROFILE = '''<?xml version="1.0" encoding="UTF-8" ?>
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <data_writer profile_name="capsule_ros_writer" is_default_profile="true">
    <times>
      <heartbeatPeriod><sec>0</sec><nanosec>50000000</nanosec></heartbeatPeriod>
    </times>
  </data_writer>
</profiles>
'''
_PROFILE_VARS = ('FASTRTPS_DEFAULT_PROFILES_FILE', 'FASTDDS_DEFAULT_PROFILES_FILE')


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

    profile = _write_fastdds_profile()
    node = None
    code = 0
    try:
        rclpy.init(args=list(args) if args is not None else sys.argv)
        executor = executor_factory() if executor_factory else SingleThreadedExecutor()
    except BaseException:
        _remove_fastdds_profile(profile)
        raise
    try:
        try:
            node = factory()     # Fast DDS reads the profile when the first node is made
        finally:
            _remove_fastdds_profile(profile)
        executor.add_node(node)
        spin_with = getattr(node, 'spin_with', None)
        if callable(spin_with):
            spin_with(executor)
        else:
            executor.spin()
        code = int(getattr(node, 'exit_code', 0) or 0)
    except (KeyboardInterrupt, ExternalShutdownException):
        code = int(getattr(node, 'exit_code', 0) or 0)
    except RCLError:  # the context was shut down (signal) while the executor was waiting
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


def _write_fastdds_profile() -> str | None:
    """:data:`FASTDDS_PROFILE` as a temporary file named in the environment (Fast DDS only, and only
    when the user has no profile of their own); returns its path, to delete once the node exists."""
    if any(os.environ.get(k) for k in _PROFILE_VARS):
        return None
    if os.environ.get('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp') not in ('rmw_fastrtps_cpp', 'rmw_fastrtps_dynamic_cpp'):
        return None
    fd, path = tempfile.mkstemp(prefix='capsule_ros_fastdds_', suffix='.xml')
    with os.fdopen(fd, 'w') as f:
        f.write(FASTDDS_PROFILE)
    os.environ[_PROFILE_VARS[0]] = path
    return path


def _remove_fastdds_profile(path: str | None) -> None:
    if path is not None:
        os.environ.pop(_PROFILE_VARS[0], None)
        try:
            os.unlink(path)
        except OSError:
            pass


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
