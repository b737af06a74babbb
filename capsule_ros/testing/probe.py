"""An in-process rclpy node for tests: wait on the graph, collect messages, call services, set parameters."""
from __future__ import annotations

import os
import threading
import time
from typing import Any, Callable, Iterable, Sequence

from ..dds import fastdds_profile
from ..nodes._common import stamp_ns as time_ns
from ..sim.contract import MARKERS, RECORDER_PROGRESS, TICK_TOPICS, TOPIC_TYPES

__all__ = ['Probe', 'Collector', 'wait_until', 'state_dict', 'stamp_ns', 'COLLECT_DEPTH']

#: default keep-last depth of :meth:`Probe.collect`: deeper than the simulator's back-pressure
#: window (``recorder_lead``, 250 ticks), as deep as its publishers' history (1000)
COLLECT_DEPTH = 1000


def wait_until(predicate: Callable[[], Any], timeout: float, what: str = 'condition',
               interval: float = 0.02) -> Any:
    """Poll ``predicate`` until it returns something truthy; AssertionError after ``timeout`` s."""
    deadline = time.monotonic() + timeout
    while True:
        value = predicate()
        if value:
            return value
        if time.monotonic() > deadline:
            raise AssertionError(f'timed out after {timeout} s waiting for {what}')
        time.sleep(interval)


class Probe:
    """In-process rclpy node (own context) spun in a thread; helpers for graph, topics, services.

    One executor thread (``SingleThreadedExecutor``): rclpy's ``MultiThreadedExecutor`` costs so
    much per callback that a probe playing the recorder (:meth:`backpressure`) held a real-time
    simulator at 1-35 % of real time; with one thread it keeps 1 kHz ``/clock`` + ``capsule/state``
    at real time.  Nothing the probe runs in a callback blocks, and the test's own thread waits on
    service futures that this thread completes.
    """

    def __init__(self, name: str = 'test_probe', domain_id: int | None = None) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        self.rclpy = rclpy
        self.context = rclpy.Context()
        if domain_id is None:
            domain_id = int(os.environ.get('ROS_DOMAIN_ID', '0'))
        os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'   # read by rcl at init
        rclpy.init(context=self.context, domain_id=domain_id)
        with fastdds_profile():   # the nodes' writer heartbeat, for the probe's publishers too
            self.node = rclpy.create_node(f'{name}_{os.getpid()}', context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._lock = threading.Lock()
        self._clients: dict[tuple[Any, str], Any] = {}
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        from rclpy.executors import ExternalShutdownException
        try:
            self.executor.spin()
        except (ExternalShutdownException, Exception):  # noqa: BLE001 - shutdown races
            pass

    # --- graph -------------------------------------------------------------------
    def wait_for_publishers(self, topic: str, count: int = 1, timeout: float = 15.0) -> None:
        wait_until(lambda: self.node.count_publishers(topic) >= count, timeout,
                   f'{count} publisher(s) on {topic}')

    def wait_for_subscribers(self, topic: str, count: int = 1, timeout: float = 15.0) -> None:
        wait_until(lambda: self.node.count_subscribers(topic) >= count, timeout,
                   f'{count} subscriber(s) on {topic}')

    def wait_for_node(self, name: str, timeout: float = 15.0) -> None:
        wait_until(lambda: name in self.node.get_node_names(), timeout, f'node {name}')

    # --- topics ------------------------------------------------------------------
    def collect(self, topic: str, msg_type: Any, qos: Any = COLLECT_DEPTH,
                keep: Callable[[Any], Any] | None = None,
                raw: bool = False, stamp: Callable[[Any], int] | None = None) -> 'Collector':
        """Subscribe and keep ``keep(msg)``; ``stamp(msg)`` (ns) feeds :meth:`backpressure`."""
        col = Collector(self, topic, msg_type, qos, keep, raw, stamp)
        return col

    def backpressure(self, collectors: Sequence['Collector']) -> None:
        """Act as a recorder for the simulator's back-pressure: publish ``capsule_recorder/progress``
        = the oldest of the latest stamps the ``collectors`` have received, so a simulator running
        as fast as possible never overruns this probe's queues: they must be at least as deep as
        the simulator's ``recorder_lead`` window (250 ticks; :data:`COLLECT_DEPTH` by default)."""
        from rosgraph_msgs.msg import Clock
        pub = self.node.create_publisher(Clock, RECORDER_PROGRESS, 10)
        watched = list(collectors)
        state = {'sent': -1}
        lock = threading.Lock()

        def on_progress() -> None:
            with lock:
                latest = min(c.latest_ns for c in watched)
                if latest != state['sent']:
                    state['sent'] = latest
                    msg = Clock()
                    msg.clock.sec, msg.clock.nanosec = divmod(latest, 1_000_000_000)
                    pub.publish(msg)

        for c in watched:
            c.on_stamp = on_progress

    def listen_like_the_recorder(self) -> None:
        """Subscribe (raw, nothing kept) to every tick topic and the markers, as the recorder does.

        With :meth:`backpressure` this probe is then a recorder to a simulator started with
        ``wait_for_recorder``: it holds time zero until it has matched this probe (its
        ``recorder_ready`` asks for the progress publisher and a subscription to each of these
        topics by the same node), instead of running free until its next look at the graph -- a run
        at ``real_time_factor`` 0 can end before the probe's subscription has matched at all.
        """
        from ..nodes._subscriptions import message_class
        have = {c.topic_name for c in self.node.subscriptions}
        for topic in (*TICK_TOPICS, MARKERS):
            if topic.lstrip('/') not in {h.lstrip('/') for h in have}:
                self.node.create_subscription(message_class(TOPIC_TYPES[topic]), topic, _ignore,
                                              COLLECT_DEPTH, raw=True)

    def publisher(self, topic: str, msg_type: Any, qos: Any = 10):
        return self.node.create_publisher(msg_type, topic, qos)

    def publish_until(self, pub, msgs: Any, done: Callable[[], Any], timeout: float = 30.0,
                      what: str = 'the message to take effect', every: float = 0.25) -> Any:
        """Publish ``msgs`` (one message or a list) again every ``every`` s until ``done()`` is
        truthy; returns its value, AssertionError after ``timeout`` s.

        ``pub.get_subscription_count()`` counts the subscriptions *this* side has matched; the
        subscriber's side may not know this publisher yet (on a loaded machine, for a while), and
        a volatile subscription drops what arrives from a publisher it has not matched.  So a test
        does not publish once and hope: it publishes until the effect is seen, as a controller
        re-sending its set-point would.  Use it only for messages whose repetition is harmless.
        """
        batch = list(msgs) if isinstance(msgs, (list, tuple)) else [msgs]
        deadline = time.monotonic() + timeout
        while True:
            for m in batch:
                pub.publish(m)
            resend = time.monotonic() + every
            while time.monotonic() < resend:
                value = done()
                if value:
                    return value
                time.sleep(0.02)
            if time.monotonic() > deadline:
                raise AssertionError(f'timed out after {timeout} s waiting for {what} '
                                     f'(published on {pub.topic_name})')

    # --- services / parameters ---------------------------------------------------
    def call(self, srv_type: Any, name: str, request: Any | None = None, timeout: float = 15.0) -> Any:
        """Call service ``name``; the client is kept for later calls (destroying a client the
        executor is still waiting on leaves an exception nobody retrieves)."""
        with self._lock:
            client = self._clients.get((srv_type, name))
            if client is None:
                client = self._clients[(srv_type, name)] = self.node.create_client(srv_type, name)
        if not client.wait_for_service(timeout_sec=timeout):
            raise AssertionError(f'service {name} not available after {timeout} s')
        future = client.call_async(request if request is not None else srv_type.Request())
        wait_until(future.done, timeout, f'response of {name}')
        return future.result()

    def set_parameters(self, node_name: str, values: dict[str, Any], timeout: float = 15.0) -> list[Any]:
        """Set parameters on another node; returns the SetParametersResult list."""
        from rcl_interfaces.srv import SetParameters
        from rclpy.parameter import Parameter
        req = SetParameters.Request()
        req.parameters = [Parameter(k, value=v).to_parameter_msg() for k, v in values.items()]
        return list(self.call(SetParameters, f'/{node_name}/set_parameters', req, timeout).results)

    def get_parameters(self, node_name: str, names: Iterable[str], timeout: float = 15.0) -> list[Any]:
        from rcl_interfaces.srv import GetParameters
        from rclpy.parameter import parameter_value_to_python
        req = GetParameters.Request()
        req.names = list(names)
        res = self.call(GetParameters, f'/{node_name}/get_parameters', req, timeout)
        return [parameter_value_to_python(v) for v in res.values]

    def close(self) -> None:
        """Stop the executor thread, then destroy the node and the context.

        The node is destroyed only once the spin thread has returned (before, it was destroyed
        after a 2 s shutdown wait whether or not the thread still ran a callback)."""
        self.executor.shutdown(timeout_sec=5.0)
        self._thread.join(timeout=10.0)
        if self._thread.is_alive() and self.context.ok():
            self.rclpy.shutdown(context=self.context)   # wakes a spin that did not see the shutdown
            self._thread.join(timeout=10.0)
        self.node.destroy_node()
        if self.context.ok():
            self.rclpy.shutdown(context=self.context)


def _ignore(_msg: Any) -> None:
    """The callback of a subscription that is there to be seen, not read."""


class Collector:
    """Messages of one topic, appended by the probe's executor thread."""

    def __init__(self, probe: Probe, topic: str, msg_type: Any, qos: Any, keep: Callable[[Any], Any] | None,
                 raw: bool, stamp: Callable[[Any], int] | None = None) -> None:
        self.probe = probe
        self._stamp = stamp
        self.latest_ns = -1
        self.on_stamp: Callable[[], None] | None = None
        self.topic = topic
        self.items: list[Any] = []
        self.recv_times: list[float] = []
        self._lock = threading.Lock()
        self._keep = keep
        self.sub = probe.node.create_subscription(msg_type, topic, self._cb, qos, raw=raw)

    def _cb(self, msg: Any) -> None:
        now = time.perf_counter()
        item = self._keep(msg) if self._keep else msg
        with self._lock:
            self.items.append(item)
            self.recv_times.append(now)
            if self._stamp is not None:
                self.latest_ns = self._stamp(msg)   # the latest received (goes back after a reset)
        if self.on_stamp is not None:
            self.on_stamp()

    def __len__(self) -> int:
        with self._lock:
            return len(self.items)

    def snapshot(self) -> list[Any]:
        with self._lock:
            return list(self.items)

    def last(self) -> Any:
        with self._lock:
            return self.items[-1] if self.items else None

    def clear(self) -> None:
        with self._lock:
            self.items.clear()
            self.recv_times.clear()

    def wait_for(self, predicate: Callable[[list[Any]], Any], timeout: float = 20.0, what: str = '') -> Any:
        return wait_until(lambda: predicate(self.snapshot()), timeout, what or f'messages on {self.topic}')

    def wait_count(self, n: int, timeout: float = 60.0) -> list[Any]:
        self.wait_for(lambda items: len(items) >= n, timeout, f'{n} messages on {self.topic}')
        return self.snapshot()

    def destroy(self) -> None:
        self.probe.node.destroy_subscription(self.sub)


def stamp_ns(msg: Any) -> int:
    """The stamp of a message in integer nanoseconds: ``clock`` of a rosgraph_msgs/Clock,
    ``header.stamp`` of anything else.

    Args:
        msg: a message with a ``clock`` or a ``header``.

    Returns:
        The stamp in ns (what :meth:`Probe.collect` takes as ``stamp``).
    """
    return time_ns(msg.clock if hasattr(msg, 'clock') else msg.header.stamp)


def state_dict(msg: Any) -> dict[str, float]:
    """``capsule/state`` (JointState: quantity names + values) as a dict, with ``t`` [s]."""
    out = dict(zip(msg.name, msg.position))
    out['t'] = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
    return out
