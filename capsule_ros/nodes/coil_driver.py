"""Coil driver node: the square-wave excitation force of eq. (28) on ``coil/force``.

The node runs on simulation time (``use_sim_time`` is always true; false is refused) and
publishes the *edges* of the wave ahead of time: each ``coil/force`` message
(geometry_msgs/WrenchStamped, ``force.x`` = ``F_e`` in N) says "``F_e`` holds
from ``header.stamp`` on".  Messages go out in stamp order, at most
``max_ahead`` of them (default 6, below the keep-last-10 queue) later than the
current simulation time and no further than ``lookahead`` seconds ahead.  The
simulator's handshake (``coil_sync``) never integrates past the latest stamp it
has received, so the force is known exactly, whatever the real-time factor.
While the force is constant (amplitude 0 or ``enabled`` false) the driver sends
a "hold" message (the same value) every ``hold_interval`` seconds of sim time.

Changes of ``amplitude``, ``frequency``, ``duty_cycle`` or ``enabled``
(parameters, or the topics ``coil/amplitude``, ``coil/frequency``,
``coil/duty_cycle``) take effect at the first period start not yet published:
the new wave starts a fresh period there (F_e = P_d for D*T, then 0).  Nothing
already published is taken back.  A time jump backwards (simulator reset or
restart) restarts the wave at the new time with a fresh period.
"""
from __future__ import annotations

import sys
import time
from typing import Any

from ._common import finite_float, ns_to_time, prepare_environment, run_node
from .params import declare, warn_unknown_overrides

prepare_environment()
from geometry_msgs.msg import WrenchStamped  # noqa: E402
from rcl_interfaces.msg import SetParametersResult  # noqa: E402
from rclpy.clock import Clock, ClockType  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402
from rosgraph_msgs.msg import Clock as ClockMsg  # noqa: E402
from std_msgs.msg import Float64  # noqa: E402

from ..model.params import ParameterError  # noqa: E402
from ..sim.contract import (CLOCK, COIL_AMPLITUDE, COIL_DRIVER_NODE, COIL_DUTY_CYCLE,  # noqa: E402
                            COIL_FORCE, COIL_FREQUENCY, SIMULATOR_NODE)
from ..sim.wave import MAX_AMPLITUDE, MAX_FREQUENCY, NS, Wave, WaveSchedule, check_value  # noqa: E402

__all__ = ['WaveSchedule', 'CoilDriver', 'main', 'MAX_FREQUENCY']

#: wall seconds at sim time 0 after which the wave is sent again from 0 (see _pump)
ZERO_RESEND = 0.5
#: why the driver runs on simulation time only
SIM_TIME_ONLY = ('use_sim_time must be true: the edges of the wave are stamped in simulation time '
                 '(/clock), which the simulator\'s handshake (coil_sync) reads')


class CoilDriver(Node):
    """rclpy node around :class:`WaveSchedule`."""

    def __init__(self) -> None:
        super().__init__(COIL_DRIVER_NODE)
        if not self.get_parameter('use_sim_time').value and \
                'use_sim_time' in getattr(self, '_parameter_overrides', {}):
            raise ValueError(f'{COIL_DRIVER_NODE}: {SIM_TIME_ONLY}')
        self.set_parameters([Parameter('use_sim_time', value=True)])
        self.exit_code = 0
        self.add_on_set_parameters_callback(self._validate)
        amp = declare(self, 'amplitude', 0.0, 'P_d of eq. (28) [N], >= 0', lo=0.0, hi=MAX_AMPLITUDE)
        freq = declare(self, 'frequency', 20.0, '1/T of eq. (28) [Hz], > 0', lo=0.0, hi=MAX_FREQUENCY)
        duty = declare(self, 'duty_cycle', 0.5, 'duty cycle D of eq. (28), 0 < D < 1', lo=0.0, hi=1.0)
        on = declare(self, 'enabled', True, 'false = F_e held at 0')
        self.lookahead = declare(self, 'lookahead', 0.25,
                                 'how far ahead of sim time edges are published [s]', lo=0.0, hi=100.0)
        self.max_ahead = declare(self, 'max_ahead', 8,
                                 'max. messages published later than the current sim time',
                                 lo=2, hi=9, integer=True)
        hold = declare(self, 'hold_interval', 0.05,
                       'sim time between hold messages while F_e is constant [s]', lo=1e-4, hi=100.0)
        self.simulator_node = declare(self, 'simulator_node', SIMULATOR_NODE,
                                      'wait until this node subscribes coil/force (empty: any subscriber)')
        self.schedule = WaveSchedule(Wave(amp, freq, duty, on), round(hold * NS))
        self.add_post_set_parameters_callback(self._applied)
        warn_unknown_overrides(self)
        # deeper than the default 10: a recorder that falls behind by a window still gets every edge
        self.pub = self.create_publisher(WrenchStamped, COIL_FORCE, 100)
        self.msg = WrenchStamped()
        self.msg.header.frame_id = 'capsule'
        for name, topic in (('amplitude', COIL_AMPLITUDE), ('frequency', COIL_FREQUENCY),
                            ('duty_cycle', COIL_DUTY_CYCLE)):
            self.create_subscription(Float64, topic, lambda m, n=name: self._on_topic(n, m.data), 10)
        self.spin_pause = 0.001   # [s] between callbacks: bounds the /clock work (see spin_with)
        self.matched = False
        self._last_match_check = 0.0
        self.last_now: int | None = None
        self.tick_ns = 1   # the simulator's tick period as seen on /clock [ns]
        # nothing is published before the first /clock: a driver that joins a running simulation
        # would otherwise stamp its first edges at 0, applied late (at once) by the simulator
        self._clock_seen = False
        self._clock_min = 0
        self._first_clock = self.create_subscription(
            ClockMsg, CLOCK, self._on_first_clock, QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT))
        self._at_zero_since: float | None = None
        self.sent = 0
        self.timer = self.create_timer(0.001, self._pump, clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.get_logger().info(
            f'coil driver: P_d={amp} N, f={freq} Hz, D={duty}, enabled={on}; '
            f'sim time={self.get_parameter("use_sim_time").value}')

    # --- inputs --------------------------------------------------------------------
    def _on_topic(self, name: str, value: float) -> None:
        try:
            check_value(name, value)
        except ParameterError as exc:
            self.get_logger().warning(f'coil/{name}: refused value {value!r} ({exc}); keeping '
                                      f'{self.get_parameter(name).value!r}')
            return
        res = self.set_parameters([Parameter(name, value=float(value))])[0]
        if not res.successful:
            self.get_logger().warning(f'coil/{name}: refused value {value!r} ({res.reason})')

    def _validate(self, params: list[Any]) -> Any:
        for p in params:
            if p.name == 'use_sim_time' and p.value is not True:
                self.get_logger().warning(f'parameter use_sim_time: refused value {p.value!r}')
                return SetParametersResult(successful=False, reason=SIM_TIME_ONLY)
            if p.name in ('amplitude', 'frequency', 'duty_cycle'):
                try:
                    check_value(p.name, p.value)
                except ParameterError as exc:
                    self.get_logger().warning(f'parameter {p.name}: refused value {p.value!r} ({exc})')
                    return SetParametersResult(successful=False, reason=str(exc))
            elif p.name in ('lookahead', 'hold_interval'):
                v = finite_float(p.value)
                if v is None or v <= 0.0:
                    reason = f'{p.name} must be a finite number > 0, got {p.value!r}'
                    self.get_logger().warning(f'parameter {p.name}: refused value {p.value!r}')
                    return SetParametersResult(successful=False, reason=reason)
        return SetParametersResult(successful=True)

    def _applied(self, params: list[Any]) -> None:
        names = {p.name for p in params}
        if names & {'amplitude', 'frequency', 'duty_cycle', 'enabled'}:
            g = self.get_parameter
            wave = Wave(float(g('amplitude').value), float(g('frequency').value),
                        float(g('duty_cycle').value), bool(g('enabled').value))
            self.schedule.request(wave)
            self.get_logger().info(f'excitation change requested: {wave} (from the next period start)')
        if 'lookahead' in names:
            self.lookahead = float(self.get_parameter('lookahead').value)
        if 'max_ahead' in names:
            self.max_ahead = int(self.get_parameter('max_ahead').value)
        if 'hold_interval' in names:
            self.schedule.hold_interval_ns = round(float(self.get_parameter('hold_interval').value) * NS)

    # --- output --------------------------------------------------------------------
    def _simulator_listening(self) -> bool:
        if self.pub.get_subscription_count() < 1:
            return False
        if not self.simulator_node:
            return True
        infos = self.get_subscriptions_info_by_topic(self.pub.topic_name)
        return any(i.node_name == self.simulator_node for i in infos) and \
            self.pub.get_subscription_count() >= len(infos)

    def _on_first_clock(self, msg: Any) -> None:
        if not self._clock_seen:
            self._clock_seen = True
            self._clock_min = msg.clock.sec * NS + msg.clock.nanosec

    def _pump(self) -> None:
        if not self._clock_seen:
            return
        now = self.get_clock().now().nanoseconds
        if self._first_clock is not None:   # until the time source has that clock too
            if now < self._clock_min:
                return
            self.destroy_subscription(self._first_clock)
            self._first_clock = None
        if self.last_now is not None and now < self.last_now:
            self.get_logger().info(f'time jumped back to {now * 1e-9:.6f} s: wave restarts there')
            self.schedule.restart(now)
            self.matched = False
        elif self.last_now is not None and now > self.last_now:
            self.tick_ns = now - self.last_now   # the simulator's tick period, or more (clocks skipped)
        if now == 0 and self.matched:
            # a simulator reset to t = 0 waits for an edge stamped 0; after back-to-back resets the
            # clock never went back (0 -> 0), so re-send from 0 while time stays there
            wall = time.monotonic()
            if self._at_zero_since is None:
                self._at_zero_since = wall
            elif wall - self._at_zero_since > ZERO_RESEND:
                self._at_zero_since = wall
                self.schedule.restart(0)
        else:
            self._at_zero_since = None
        self.last_now = now
        if not self.matched:
            wall = time.monotonic()
            if wall - self._last_match_check < 0.02:   # graph queries are slow: ~50 Hz
                return
            self._last_match_check = wall
            self.matched = self._simulator_listening()
            if not self.matched:
                return
        for t_ns, value in self.schedule.extend(now, round(self.lookahead * NS), self.max_ahead, self.tick_ns):
            ns_to_time(t_ns, self.msg.header.stamp)
            self.msg.wrench.force.x = value
            self.pub.publish(self.msg)
            self.sent += 1

    def spin_with(self, executor: Any) -> None:
        """Spin with a pause between callbacks (at most ~500/s).

        The /clock subscription of use_sim_time is best effort with depth 1: while
        this node pauses, newer clocks overwrite older ones in the reader, so a
        10 kHz /clock costs this process a few hundred callbacks per second,
        not a whole core.
        """
        from rclpy.executors import ExternalShutdownException
        from rclpy._rclpy_pybind11 import RCLError
        while self.context.ok():
            try:
                executor.spin_once(timeout_sec=0.1)
            except (ExternalShutdownException, RCLError, RuntimeError):   # shut down mid-take: clean
                if self.context.ok():
                    raise
                break
            time.sleep(self.spin_pause)



def main(args: list[str] | None = None) -> int:
    return run_node(CoilDriver, args)


if __name__ == '__main__':
    sys.exit(main())
