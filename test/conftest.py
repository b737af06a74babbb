"""Shared fixtures for the ROS integration tests of capsule_ros.

* every test session uses its own ``ROS_DOMAIN_ID`` (70-99, chosen from the
  pid) and ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``, set in this process and
  handed to every child;
* :func:`start_node` / the ``launch`` fixture start the real executables as
  separate processes (``python -m capsule_ros.nodes.<name>`` from this source
  tree, so no reinstall is needed) and always stop them at teardown;
* :class:`Probe` (fixture ``probe``) is an in-process rclpy node with its own
  context, spun in a background thread, with helpers that wait on the graph
  (never fixed sleeps), collect messages, call services and set parameters.

Other test files may import :func:`ros_env`, :func:`start_node`, :class:`Probe`,
:class:`NodeProcess` and :func:`wait_until` from here.
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any, Callable, Iterable, Sequence

import pytest

REPO = Path(__file__).resolve().parent.parent
DOMAIN_RANGE = (70, 99)
DEFAULT_CONFIG = REPO / 'config' / 'default.yaml'
NODE_NAMES = {'simulator': 'capsule_simulator', 'coil_driver': 'coil_driver', 'recorder': 'capsule_recorder'}


def _pick_domain() -> int:
    env = os.environ.get('CAPSULE_TEST_DOMAIN_ID')
    if env:
        return int(env)
    lo, hi = DOMAIN_RANGE
    return lo + os.getpid() % (hi - lo + 1)


DOMAIN_ID = _pick_domain()
# This process (the probe nodes) must never talk beyond loopback either.
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ['ROS_DOMAIN_ID'] = str(DOMAIN_ID)
os.environ.setdefault('AMENT_PREFIX_PATH', sys.prefix)


def ros_env(domain_id: int = DOMAIN_ID, extra: dict[str, str] | None = None) -> dict[str, str]:
    """Environment for a child ROS process: own domain, loopback discovery, this source tree."""
    env = dict(os.environ)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env['ROS_DOMAIN_ID'] = str(domain_id)
    env['PYTHONPATH'] = os.pathsep.join([str(REPO)] + [p for p in env.get('PYTHONPATH', '').split(os.pathsep) if p])
    env['PYTHONUNBUFFERED'] = '1'
    env.setdefault('AMENT_PREFIX_PATH', sys.prefix)
    env.pop('ROS_LOCALHOST_ONLY', None)
    if extra:
        env.update(extra)
    return env


def wait_until(predicate: Callable[[], Any], timeout: float, what: str = 'condition',
               interval: float = 0.02) -> Any:
    """Poll ``predicate`` until it returns something truthy; fail the test after ``timeout`` s."""
    deadline = time.monotonic() + timeout
    while True:
        value = predicate()
        if value:
            return value
        if time.monotonic() > deadline:
            raise AssertionError(f'timed out after {timeout} s waiting for {what}')
        time.sleep(interval)


class NodeProcess:
    """A child process running one capsule_ros executable; stopped for sure by :meth:`stop`."""

    def __init__(self, name: str, args: Sequence[str], log_dir: Path, env: dict[str, str],
                 module: str | None = None) -> None:
        self.name = name
        module = module or f'capsule_ros.nodes.{name}'
        self.cmd = [sys.executable, '-m', module, *args]
        log_dir.mkdir(parents=True, exist_ok=True)
        stem = f'{name}-{int(time.monotonic() * 1e6)}'
        self.out_path = log_dir / f'{stem}.out'
        self.err_path = log_dir / f'{stem}.err'
        self._out = open(self.out_path, 'wb')
        self._err = open(self.err_path, 'wb')
        self.proc = subprocess.Popen(self.cmd, cwd=str(REPO), env=env, stdout=self._out,
                                     stderr=self._err, stdin=subprocess.DEVNULL,
                                     start_new_session=True)

    @property
    def pid(self) -> int:
        return self.proc.pid

    def alive(self) -> bool:
        return self.proc.poll() is None

    def output(self) -> str:
        self._out.flush()
        self._err.flush()
        return self.out_path.read_text(errors='replace') + self.err_path.read_text(errors='replace')

    def wait(self, timeout: float) -> int:
        return self.proc.wait(timeout=timeout)

    def stop(self, timeout: float = 8.0) -> int | None:
        """SIGINT, then SIGTERM, then SIGKILL -- only this process (and its own group)."""
        if self.proc.poll() is None:
            for sig, wait in ((signal.SIGINT, timeout), (signal.SIGTERM, 3.0), (signal.SIGKILL, 3.0)):
                try:
                    self.proc.send_signal(sig)
                except ProcessLookupError:
                    break
                try:
                    self.proc.wait(timeout=wait)
                    break
                except subprocess.TimeoutExpired:
                    continue
        if self.proc.poll() is None:  # pragma: no cover - last resort on the group we created
            try:
                os.killpg(self.proc.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            self.proc.wait(timeout=3.0)
        self._out.close()
        self._err.close()
        return self.proc.returncode


def start_node(name: str, args: Sequence[str] = (), *, log_dir: Path, params_file: Path | str | None = DEFAULT_CONFIG,
               params: dict[str, Any] | None = None, env: dict[str, str] | None = None,
               module: str | None = None) -> NodeProcess:
    """Start executable ``name`` (simulator, coil_driver, recorder) with ROS args."""
    ros_args: list[str] = []
    if params_file is not None:
        ros_args += ['--params-file', str(params_file)]
    node = NODE_NAMES.get(name, '')
    for key, value in (params or {}).items():
        # node-qualified: a plain "-p" loses against the node's section of a params file
        ros_args += ['-p', f'{node}:{key}:={_param_text(value)}' if node else f'{key}:={_param_text(value)}']
    full = list(args)
    if ros_args:
        full += ['--ros-args', *ros_args]
    return NodeProcess(name, full, log_dir, env or ros_env(), module=module)


def stamp_ns(msg: Any) -> int:
    """header.stamp (or clock) of a message in integer nanoseconds."""
    st = msg.clock if hasattr(msg, 'clock') else msg.header.stamp
    return st.sec * 1_000_000_000 + st.nanosec


def _param_text(value: Any) -> str:
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, (list, tuple)):
        return '[' + ','.join(_param_text(v) for v in value) + ']'
    if isinstance(value, float):
        return repr(value)
    return str(value)


class Probe:
    """In-process rclpy node (own context) spun in a thread; helpers for graph, topics, services."""

    def __init__(self, name: str = 'test_probe', domain_id: int = DOMAIN_ID) -> None:
        import rclpy
        from rclpy.executors import MultiThreadedExecutor

        self.rclpy = rclpy
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = rclpy.create_node(f'{name}_{os.getpid()}', context=self.context)
        self.executor = MultiThreadedExecutor(num_threads=2, context=self.context)
        self.executor.add_node(self.node)
        self._lock = threading.Lock()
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
    def collect(self, topic: str, msg_type: Any, qos: Any = 10, keep: Callable[[Any], Any] | None = None,
                raw: bool = False, stamp: Callable[[Any], int] | None = None) -> 'Collector':
        """Subscribe and keep ``keep(msg)``; ``stamp(msg)`` (ns) feeds :meth:`backpressure`."""
        col = Collector(self, topic, msg_type, qos, keep, raw, stamp)
        return col

    def backpressure(self, collectors: Sequence['Collector']) -> None:
        """Act as a recorder for the simulator's back-pressure: publish ``capsule_recorder/progress``
        = the oldest of the latest stamps the ``collectors`` have received, so a simulator running
        as fast as possible never overruns this probe's keep-last-10 queues."""
        from rosgraph_msgs.msg import Clock
        pub = self.node.create_publisher(Clock, 'capsule_recorder/progress', 10)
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

    def publisher(self, topic: str, msg_type: Any, qos: Any = 10):
        return self.node.create_publisher(msg_type, topic, qos)

    def publish_until_matched(self, pub, msg, subscribers: int = 1, timeout: float = 15.0) -> None:
        wait_until(lambda: pub.get_subscription_count() >= subscribers, timeout,
                   f'{subscribers} subscriber(s) on {pub.topic_name}')
        pub.publish(msg)

    # --- services / parameters ---------------------------------------------------
    def call(self, srv_type: Any, name: str, request: Any | None = None, timeout: float = 15.0) -> Any:
        client = self.node.create_client(srv_type, name)
        try:
            if not client.wait_for_service(timeout_sec=timeout):
                raise AssertionError(f'service {name} not available after {timeout} s')
            future = client.call_async(request if request is not None else srv_type.Request())
            wait_until(future.done, timeout, f'response of {name}')
            return future.result()
        finally:
            self.node.destroy_client(client)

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
        self.executor.shutdown(timeout_sec=2.0)
        self.node.destroy_node()
        if self.context.ok():
            self.rclpy.shutdown(context=self.context)
        self._thread.join(timeout=5.0)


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


# --- fixtures ----------------------------------------------------------------------------
@pytest.fixture(scope='session')
def domain_id() -> int:
    return DOMAIN_ID


@pytest.fixture
def probe():
    p = Probe()
    try:
        yield p
    finally:
        p.close()


@pytest.fixture
def launch(tmp_path):
    """``launch(name, args=(), params=..., params_file=...)`` -> NodeProcess, all stopped at teardown."""
    procs: list[NodeProcess] = []

    def _start(name: str, args: Sequence[str] = (), **kw: Any) -> NodeProcess:
        kw.setdefault('log_dir', tmp_path / 'logs')
        proc = start_node(name, args, **kw)
        procs.append(proc)
        return proc

    try:
        yield _start
    finally:
        for proc in reversed(procs):
            proc.stop()
