"""Small pieces every capsule_ros node shares: environment, start-up, parameters, a clean exit."""
from __future__ import annotations

import math
import os
import sys
from typing import Any, Callable, Sequence

__all__ = ['prepare_environment', 'run_node', 'declare', 'stamp_ns', 'ns_to_time', 'finite_float',
           'DEFAULT_QOS_DEPTH']

#: every contract topic uses the default QoS: reliable, volatile, keep last 10
DEFAULT_QOS_DEPTH = 10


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

    rclpy.init(args=list(args) if args is not None else sys.argv)
    node = None
    executor = executor_factory() if executor_factory else SingleThreadedExecutor()
    code = 0
    try:
        node = factory()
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


def declare(node: Any, name: str, default: Any, description: str, *, lo: float | None = None,
            hi: float | None = None, integer: bool = False, read_only: bool = False,
            extra: str = '') -> Any:
    """Declare one parameter with a descriptor (and range); a bad given value -> ValueError.

    ``lo``/``hi`` make a FloatingPointRange (or IntegerRange with ``integer``),
    which ROS checks on every set; stricter checks (open bounds, consistency)
    belong in the node's on-set callback.
    """
    from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
    from rclpy.exceptions import ParameterException

    desc = ParameterDescriptor(name=name, description=description, read_only=read_only,
                               additional_constraints=extra)
    if lo is not None or hi is not None:
        if integer:
            desc.integer_range = [IntegerRange(from_value=int(lo if lo is not None else -2**62),
                                               to_value=int(hi if hi is not None else 2**62), step=1)]
        else:
            desc.floating_point_range = [FloatingPointRange(
                from_value=float(lo if lo is not None else -sys.float_info.max),
                to_value=float(hi if hi is not None else sys.float_info.max), step=0.0)]
    try:
        return node.declare_parameter(name, default, desc).value
    except ParameterException as exc:
        raise ValueError(f'parameter {name}: {exc}') from None
    except TypeError as exc:  # pragma: no cover - rclpy raises this for some type mismatches
        raise ValueError(f'parameter {name}: {exc}') from None


def finite_float(value: Any) -> float | None:
    """``float(value)`` when it is a finite real number (not bool), else None."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return None
    value = float(value)
    return value if math.isfinite(value) else None


def stamp_ns(stamp: Any) -> int:
    """builtin_interfaces/Time -> integer nanoseconds."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def ns_to_time(ns: int, out: Any) -> Any:
    """Write integer nanoseconds into a builtin_interfaces/Time ``out`` (returned)."""
    sec, nsec = divmod(int(ns), 1_000_000_000)
    out.sec = sec
    out.nanosec = nsec
    return out
