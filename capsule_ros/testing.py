"""A pytest plugin for testing capsule controllers against the simulated intestine.

Installing capsule_ros registers this module as a pytest plugin (entry point
``pytest11``), so its fixtures are available in any test suite:

``capsule_sim``
    a factory: ``run = capsule_sim(params_file=None, overrides=None, record=True)``
    starts ``simulator`` and ``coil_driver`` (and a ``recorder``) as separate
    processes on a fresh ``ROS_DOMAIN_ID`` with
    ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``, waits on the graph until they
    are ready and returns a :class:`CapsuleRun`.  Everything is stopped at
    teardown, also when the test fails.  On failure the MCAP recording of the
    run is kept and its path added to the failure report.

The simulator runs as fast as possible in its deterministic mode (it never
integrates past the excitation the coil driver has announced), so a controller
test gives the same verdict every time and takes as little wall time as the
machine allows.

:class:`CapsuleRun` helpers: :meth:`~CapsuleRun.set_excitation`,
:meth:`~CapsuleRun.latest`, :meth:`~CapsuleRun.run_until`,
:meth:`~CapsuleRun.start_controller` (your controller as another process),
:attr:`~CapsuleRun.node` (an rclpy node of the test's own, to publish and
subscribe from the test).

The building blocks (:class:`NodeProcess`, :class:`Probe`, :func:`wait_until`)
are also what capsule_ros's own integration tests use.
"""
from __future__ import annotations

import itertools
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping, Sequence

import pytest

__all__ = ['CapsuleRun', 'NodeProcess', 'Probe', 'Collector', 'wait_until', 'fresh_domain_id', 'param_text',
           'child_env', 'param_args']

NODE_NAMES = {'simulator': 'capsule_simulator', 'coil_driver': 'coil_driver',
              'recorder': 'capsule_recorder', 'fold_climber': 'fold_climber', 'replay': 'capsule_replay'}

#: domain ids the harness hands out (``CAPSULE_ROS_DOMAIN_RANGE=lo-hi`` to change)
_DOMAIN_RANGE = (120, 200)
_domain_counter = itertools.count()


def fresh_domain_id() -> int:
    """A ROS_DOMAIN_ID for one run: from the pid and a counter, so parallel runs differ."""
    lo, hi = _DOMAIN_RANGE
    spec = os.environ.get('CAPSULE_ROS_DOMAIN_RANGE')
    if spec:
        lo, hi = (int(v) for v in spec.split('-', 1))
    span = hi - lo + 1
    return lo + (os.getpid() * 7 + next(_domain_counter)) % span


def child_env(domain_id: int, extra: Mapping[str, str] | None = None) -> dict[str, str]:
    """Environment of a child ROS process: its domain, loopback discovery only."""
    env = dict(os.environ)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env['ROS_DOMAIN_ID'] = str(domain_id)
    env.pop('ROS_LOCALHOST_ONLY', None)   # deprecated; conflicts with the discovery range
    env['PYTHONUNBUFFERED'] = '1'
    env.setdefault('AMENT_PREFIX_PATH', sys.prefix)
    if extra:
        env.update(extra)
    return env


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


def param_text(value: Any) -> str:
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, (list, tuple)):
        return '[' + ','.join(param_text(v) for v in value) + ']'
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, str):
        return f'"{value}"' if value == '' or value[0].isdigit() else value
    return str(value)


def param_args(node: str, params_file: str | os.PathLike | None,
               params: Mapping[str, Any] | None) -> list[str]:
    """``--ros-args --params-file F -p node:name:=value ...`` (node-qualified: beats the file)."""
    ros: list[str] = []
    if params_file is not None:
        ros += ['--params-file', str(params_file)]
    for key, value in (params or {}).items():
        ros += ['-p', f'{node}:{key}:={param_text(value)}' if node else f'{key}:={param_text(value)}']
    return ['--ros-args', *ros] if ros else []


class NodeProcess:
    """A child process running one executable; :meth:`stop` ends it for sure."""

    def __init__(self, name: str, cmd: Sequence[str], log_dir: Path, env: dict[str, str],
                 cwd: str | os.PathLike | None = None) -> None:
        self.name = name
        self.cmd = list(cmd)
        log_dir.mkdir(parents=True, exist_ok=True)
        stem = f'{name}-{time.monotonic_ns()}'
        self.out_path = log_dir / f'{stem}.out'
        self.err_path = log_dir / f'{stem}.err'
        self._out = open(self.out_path, 'wb')
        self._err = open(self.err_path, 'wb')
        self.proc = subprocess.Popen(self.cmd, cwd=str(cwd) if cwd else None, env=env,
                                     stdout=self._out, stderr=self._err, stdin=subprocess.DEVNULL,
                                     start_new_session=True)

    @classmethod
    def node(cls, name: str, args: Sequence[str], log_dir: Path, env: dict[str, str],
             module: str | None = None, cwd: str | os.PathLike | None = None) -> 'NodeProcess':
        """Start a capsule_ros executable by module (works in a venv and a colcon install alike)."""
        module = module or f'capsule_ros.nodes.{name}'
        return cls(name, [sys.executable, '-m', module, *args], log_dir, env, cwd)

    @property
    def pid(self) -> int:
        return self.proc.pid

    def alive(self) -> bool:
        return self.proc.poll() is None

    def output(self) -> str:
        """What the process printed (stdout then stderr), also after :meth:`stop`."""
        for fh in (self._out, self._err):
            if not fh.closed:
                fh.flush()
        return self.out_path.read_text(errors='replace') + self.err_path.read_text(errors='replace')

    def wait(self, timeout: float) -> int:
        return self.proc.wait(timeout=timeout)

    def stop(self, timeout: float = 8.0) -> int | None:
        """SIGINT (a clean exit), then SIGTERM, then SIGKILL of the process group."""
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
        if self.proc.poll() is None:
            try:
                os.killpg(self.proc.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            self.proc.wait(timeout=3.0)
        self._out.close()
        self._err.close()
        return self.proc.returncode


class Probe:
    """In-process rclpy node (own context) spun in a thread; helpers for graph, topics, services."""

    def __init__(self, name: str = 'test_probe', domain_id: int | None = None) -> None:
        import rclpy
        from rclpy.executors import MultiThreadedExecutor

        self.rclpy = rclpy
        self.context = rclpy.Context()
        if domain_id is None:
            domain_id = int(os.environ.get('ROS_DOMAIN_ID', '0'))
        os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'   # read by rcl at init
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


def state_dict(msg: Any) -> dict[str, float]:
    """``capsule/state`` (JointState: quantity names + values) as a dict, with ``t`` [s]."""
    out = dict(zip(msg.name, msg.position))
    out['t'] = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
    return out


class CapsuleRun:
    """Simulator + coil driver (+ recorder) of one test, on a domain of their own."""

    def __init__(self, log_dir: Path, params_file: str | os.PathLike | None = None,
                 overrides: Mapping[str, Any] | None = None, record: bool = True,
                 recording: Path | None = None, real_time_factor: float = 0.0,
                 publish_rate: float = 1000.0, keep_history: int = 200_000,
                 startup_timeout: float = 60.0) -> None:
        from .config import default_config_path
        from .nodes._common import prepare_environment

        prepare_environment()
        self.domain_id = fresh_domain_id()
        self.env = child_env(self.domain_id)
        self.log_dir = Path(log_dir)
        self.params_file = Path(params_file) if params_file else default_config_path()
        self.recording = recording if record else None
        self.processes: list[NodeProcess] = []
        self.probe: Probe | None = None
        self._history_cap = keep_history
        try:
            self._start(overrides or {}, real_time_factor, publish_rate, startup_timeout)
        except BaseException:
            self.close()
            raise

    # ------------------------------------------------------------------ start / stop
    def _start_node(self, name: str, params: Mapping[str, Any], params_file: Path | None) -> NodeProcess:
        proc = NodeProcess.node(name, param_args(NODE_NAMES.get(name, ''), params_file, params),
                                self.log_dir, self.env, cwd=self.log_dir)
        self.processes.append(proc)
        return proc

    def _start(self, overrides: Mapping[str, Any], rtf: float, rate: float, timeout: float) -> None:
        from std_msgs.msg import Float64
        from sensor_msgs.msg import JointState

        self.probe = Probe('capsule_harness', self.domain_id)
        self._states = self.probe.collect('capsule/state', JointState, 100, keep=state_dict,
                                          stamp=lambda m: m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec)
        if self.recording is None:
            # no recorder: the harness itself holds the simulator back so it loses no state
            self.probe.backpressure([self._states])
        sim_params = {'real_time_factor': float(rtf), 'publish_rate': float(rate), 'coil_sync': True,
                      **dict(overrides)}
        if self.recording is not None:
            self.recording.parent.mkdir(parents=True, exist_ok=True)
            self._start_node('recorder', {'output': str(self.recording)}, None)
            sim_params['wait_for_recorder'] = True
        self.simulator = self._start_node('simulator', sim_params, self.params_file)
        self.coil_driver = self._start_node('coil_driver', {'amplitude': 0.0}, self.params_file)
        self._pubs = {name: self.probe.publisher(f'coil/{name}', Float64)
                      for name in ('amplitude', 'frequency', 'duty_cycle')}
        try:
            for pub in self._pubs.values():
                wait_until(lambda: pub.get_subscription_count() >= 1 or self._died(), timeout,
                           f'coil driver subscribing to {pub.topic_name}')
            self._states.wait_for(lambda items: items or self._died(), timeout,
                                  'the first capsule/state from the simulator')
            if self._died():
                raise RuntimeError(self._death_report())
        except AssertionError as exc:
            raise RuntimeError(f'{exc}\n{self._death_report()}') from None

    def _died(self) -> bool:
        return any(not p.alive() for p in self.processes)

    def _death_report(self) -> str:
        lines = []
        for p in self.processes:
            state = 'running' if p.alive() else f'exited with {p.proc.returncode}'
            lines.append(f'--- {p.name} ({state}) ---\n{p.output()[-3000:]}')
        return '\n'.join(lines)

    def close(self) -> None:
        """Stop every process (recorder last, so it records the end) and the probe."""
        for proc in sorted(self.processes, key=lambda p: p.name == 'recorder'):
            proc.stop()
        if self.probe is not None:
            self.probe.close()
            self.probe = None

    # ------------------------------------------------------------------ helpers
    @property
    def node(self):
        """The test's own rclpy node (publish, subscribe, call services from the test)."""
        return self.probe.node

    def start_controller(self, cmd: Sequence[str] | str, params: Mapping[str, Any] | None = None) -> NodeProcess:
        """Start a controller as a separate process on this run's domain.

        ``cmd`` is a capsule_ros executable name (e.g. ``'fold_climber'``) or a full
        command line (a list) of your own.
        """
        if isinstance(cmd, str):
            return self._start_node(cmd, params or {}, None)
        proc = NodeProcess(Path(cmd[0]).name, [*cmd, *param_args('', None, params)], self.log_dir, self.env,
                           cwd=self.log_dir)
        self.processes.append(proc)
        return proc

    def set_excitation(self, amplitude: float | None = None, frequency: float | None = None,
                       duty_cycle: float | None = None) -> None:
        """Publish excitation settings on coil/amplitude, coil/frequency, coil/duty_cycle."""
        from std_msgs.msg import Float64
        for name, value in (('frequency', frequency), ('duty_cycle', duty_cycle), ('amplitude', amplitude)):
            if value is not None:
                self._pubs[name].publish(Float64(data=float(value)))

    def latest(self) -> dict[str, float] | None:
        """The newest capsule/state as a dict (x_c, v_c, x_m, ..., gamma, t), or None."""
        return self._states.last()

    def history(self) -> list[dict[str, float]]:
        """Every capsule/state received so far (oldest first)."""
        return self._states.snapshot()

    def run_until(self, condition: Callable[[dict[str, float]], bool], sim_time: float,
                  wall_timeout: float | None = None) -> dict[str, float]:
        """Wait until ``condition(state)`` holds; AssertionError once ``sim_time`` s passed.

        ``sim_time`` is counted from now, in simulation time.  Returns the first
        state for which the condition held.
        """
        start = self.latest()
        t0 = start['t'] if start else 0.0
        wall_timeout = wall_timeout if wall_timeout is not None else max(60.0, 20.0 * sim_time)
        seen = [0]
        deadline = time.monotonic() + wall_timeout
        while True:
            items = self._states.snapshot()
            for s in items[seen[0]:]:
                if s['t'] >= t0 and condition(s):
                    return s
                if s['t'] > t0 + sim_time:
                    raise AssertionError(
                        f'condition not met within {sim_time} s of simulation time '
                        f'(t = {s["t"]:.3f} s, x_c = {s.get("x_c", float("nan")):.5f} m)')
            seen[0] = len(items)
            if len(items) > self._history_cap:
                self._states.clear()
                seen[0] = 0
            if self._died():
                raise AssertionError(f'a node died during the run:\n{self._death_report()}')
            if time.monotonic() > deadline:
                last = items[-1] if items else None
                raise AssertionError(f'wall-clock timeout ({wall_timeout} s) at state {last}')
            time.sleep(0.005)


# ---------------------------------------------------------------------- pytest plugin
_RECORDINGS = pytest.StashKey[list]()
_FAILED = pytest.StashKey[bool]()


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    """On a failure, say where the recording of the run is kept (it is not deleted)."""
    outcome = yield
    report = outcome.get_result()
    runs = item.stash.get(_RECORDINGS, None)
    if not runs or not report.failed:
        return
    item.stash[_FAILED] = True
    paths = [str(r.recording) for r in runs if r.recording is not None]
    if paths:
        text = '\n'.join(f'the MCAP recording of this run is kept at {p}' for p in paths)
        if hasattr(report.longrepr, 'addsection'):
            report.longrepr.addsection('capsule_ros recording', text)
        else:
            report.sections.append(('capsule_ros recording', text))


@pytest.fixture
def capsule_sim(request, tmp_path):
    """Factory fixture: ``capsule_sim(params_file=None, overrides=None, record=True, ...)``."""
    runs: list[CapsuleRun] = []
    request.node.stash[_RECORDINGS] = runs
    counter = itertools.count()

    def start(params_file: str | os.PathLike | None = None, overrides: Mapping[str, Any] | None = None,
              record: bool = True, **kw: Any) -> CapsuleRun:
        n = next(counter)
        recording = tmp_path / f'capsule_run_{n}.mcap'
        run = CapsuleRun(tmp_path / f'logs_{n}', params_file, overrides, record, recording, **kw)
        runs.append(run)
        return run

    yield start
    for run in runs:
        run.close()
    if not request.node.stash.get(_FAILED, False):
        for run in runs:
            if run.recording is not None and run.recording.exists():
                run.recording.unlink()
