"""A controller-like outside client of the simulator (used by a test and benchmarks/bench_nodes.py).

    python test/controller_client.py [--rate 20] [--duration 0]

It does what a user's controller typically does: one node, one single-threaded
executor, default QoS (reliable, keep last 10) subscriptions with a Python
callback per message on ``/clock``, ``capsule/pose``, ``capsule/pitch``,
``capsule/resisting_force`` and ``coil/force``, and a ``coil/amplitude``
command published at ``--rate`` Hz of wall time, computed from the latest pitch.
On SIGINT/SIGTERM (or after ``--duration`` s) it prints one JSON line with what
it received: ``{"received": {topic: count}, "last_clock_ns": ..., "commands": n}``.
"""
from __future__ import annotations

import argparse
import json
import os
import signal
import sys

os.environ.setdefault('AMENT_PREFIX_PATH', sys.prefix)

from capsule_ros.sim import contract  # noqa: E402

TOPICS = (contract.CLOCK, contract.POSE, contract.PITCH, contract.RESISTING_FORCE, contract.COIL_FORCE)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--rate', type=float, default=20.0, help='coil/amplitude commands per wall second')
    ap.add_argument('--duration', type=float, default=0.0, help='wall seconds to run (0: until a signal)')
    opts = ap.parse_args(argv)

    import rclpy
    from geometry_msgs.msg import PoseStamped, WrenchStamped
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
    from rosgraph_msgs.msg import Clock
    from std_msgs.msg import Float64

    rclpy.init(signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    node = rclpy.create_node(f'controller_like_{os.getpid()}')
    received = dict.fromkeys(TOPICS, 0)
    latest = {'clock_ns': -1, 'pitch': 0.0, 'x': 0.0, 'force': 0.0, 'resist': 0.0}

    def on_clock(m: Clock) -> None:
        received[contract.CLOCK] += 1
        latest['clock_ns'] = m.clock.sec * 1_000_000_000 + m.clock.nanosec

    def on_pose(m: PoseStamped) -> None:
        received[contract.POSE] += 1
        latest['x'] = m.pose.position.x

    def on_pitch(m: Float64) -> None:
        received[contract.PITCH] += 1
        latest['pitch'] = m.data

    def on_resist(m: WrenchStamped) -> None:
        received[contract.RESISTING_FORCE] += 1
        latest['resist'] = m.wrench.force.x

    def on_force(m: WrenchStamped) -> None:
        received[contract.COIL_FORCE] += 1
        latest['force'] = m.wrench.force.x

    node.create_subscription(Clock, contract.CLOCK, on_clock, 10)
    node.create_subscription(PoseStamped, contract.POSE, on_pose, 10)
    node.create_subscription(Float64, contract.PITCH, on_pitch, 10)
    node.create_subscription(WrenchStamped, contract.RESISTING_FORCE, on_resist, 10)
    node.create_subscription(WrenchStamped, contract.COIL_FORCE, on_force, 10)
    pub = node.create_publisher(Float64, contract.COIL_AMPLITUDE, 10)
    commands = [0]

    def command() -> None:
        # a trivial law: a little more push while the head is up on a fold
        pub.publish(Float64(data=0.025 if latest['pitch'] > 0.0 else 0.024))
        commands[0] += 1

    node.create_timer(1.0 / opts.rate, command)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    stop = {'now': False}

    def on_signal(signum, frame) -> None:  # noqa: ARG001
        stop['now'] = True

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    if opts.duration > 0:
        node.create_timer(opts.duration, lambda: stop.update(now=True))
    try:
        while not stop['now']:
            executor.spin_once(timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    print(json.dumps({'received': received, 'last_clock_ns': latest['clock_ns'], 'commands': commands[0]}),
          flush=True)
    executor.shutdown()
    node.destroy_node()
    rclpy.shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
