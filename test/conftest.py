"""Shared fixtures for the ROS integration tests of capsule_ros.

* every test session uses its own ``ROS_DOMAIN_ID`` (70-99, chosen from the pid,
  skipping domains in use) and ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``, set in this process and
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
import sys
from pathlib import Path
from typing import Any, Sequence

import pytest

from capsule_ros.testing import Collector, param_text, wait_until  # noqa: F401 - re-exported to the tests
from capsule_ros.testing import NodeProcess as _NodeProcess
from capsule_ros.testing import Probe as _Probe

REPO = Path(__file__).resolve().parent.parent
DOMAIN_RANGE = (70, 99)
DEFAULT_CONFIG = REPO / 'config' / 'default.yaml'
NODE_NAMES = {'simulator': 'capsule_simulator', 'coil_driver': 'coil_driver', 'recorder': 'capsule_recorder'}


def _pick_domain() -> int:
    env = os.environ.get('CAPSULE_TEST_DOMAIN_ID')
    if env:
        return int(env)
    from capsule_ros.processes import pick_domain_id
    return pick_domain_id(*DOMAIN_RANGE)   # from the pid, skipping domains in use on this host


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


class NodeProcess(_NodeProcess):
    """``capsule_ros.nodes.<name>`` (or ``module``) of this source tree as a child process."""

    def __init__(self, name: str, args: Sequence[str], log_dir: Path, env: dict[str, str],
                 module: str | None = None) -> None:
        module = module or f'capsule_ros.nodes.{name}'
        super().__init__(name, [sys.executable, '-m', module, *args], log_dir, env, cwd=REPO)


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
        ros_args += ['-p', f'{node}:{key}:={param_text(value)}' if node else f'{key}:={param_text(value)}']
    full = list(args)
    if ros_args:
        full += ['--ros-args', *ros_args]
    return NodeProcess(name, full, log_dir, env or ros_env(), module=module)


def stamp_ns(msg: Any) -> int:
    """header.stamp (or clock) of a message in integer nanoseconds."""
    st = msg.clock if hasattr(msg, 'clock') else msg.header.stamp
    return st.sec * 1_000_000_000 + st.nanosec


class Probe(_Probe):
    """The harness's probe node, on this session's domain by default."""

    def __init__(self, name: str = 'test_probe', domain_id: int = DOMAIN_ID) -> None:
        super().__init__(name, domain_id)


# --- fixtures ----------------------------------------------------------------------------
@pytest.fixture(scope='module')
def private_map_cache(tmp_path_factory):
    """A resistance-map cache of the module's own (``CAPSULE_ROS_CACHE``): its maps neither come
    from nor fill the shared one.  Use with ``pytestmark = pytest.mark.usefixtures(...)``."""
    mp = pytest.MonkeyPatch()
    mp.setenv('CAPSULE_ROS_CACHE', str(tmp_path_factory.mktemp('cache')))
    yield
    mp.undo()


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


_LAUNCHED = pytest.StashKey[list]()
#: lines of each launched process's output shown with a failed test
OUTPUT_TAIL = 40


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    """A failed test shows the end of what each process it launched printed (a CI log is all
    there is to read afterwards)."""
    outcome = yield
    report = outcome.get_result()
    procs = item.stash.get(_LAUNCHED, None)
    if not procs or not report.failed:
        return
    for proc in procs:
        lines = proc.output().splitlines()[-OUTPUT_TAIL:]
        state = 'running' if proc.alive() else f'exit {proc.returncode}'
        report.sections.append((f'{proc.name} (pid {proc.pid}, {state}), last {len(lines)} lines',
                                '\n'.join(lines)))


@pytest.fixture
def launch(request, tmp_path):
    """``launch(name, args=(), params=..., params_file=...)`` -> NodeProcess, all stopped at teardown."""
    procs: list[NodeProcess] = []
    request.node.stash[_LAUNCHED] = procs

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


# --- the quick tier ----------------------------------------------------------------------
#: ``scripts/run-tests --quick`` (CAPSULE_QUICK=1): every module that starts no ROS process,
#: plus one smoke test over DDS of each node (simulator and coil driver, recorder, replay,
#: fold_climber, a lockstep controller).  The full suite stays what CI runs.
QUICK_MODULES = {
    'test_architecture.py', 'test_bag_io.py', 'test_classify.py', 'test_contact.py', 'test_control.py',
    'test_dynamics.py', 'test_equilibrium.py', 'test_foxglove_layout.py', 'test_hostile_files.py',
    'test_lockstep_units.py', 'test_nodes_units.py', 'test_params.py', 'test_paths.py', 'test_scene.py',
    'test_sim_pacing.py', 'test_sim_runner.py', 'test_sim_wave.py', 'test_launch_args.py', 'test_sweep.py',
    'test_bag_hostile.py', 'test_cli_refusals.py', 'test_fuzz_surfaces.py', 'test_hostile_model.py', 'test_render.py',
}
QUICK_SMOKE = (
    'test/test_nodes_ros.py::test_forward_motion_crosses_fold_with_contract_signs_and_units',
    'test/test_recorder.py::test_records_every_message_with_values_schemas_and_qos',
    'test/test_replay.py::test_record_replay_record_gives_the_same_messages',
    'test/test_harness.py::test_fold_climber_crosses_within_the_stated_time[default.yaml-15.0]',
    'test/test_lockstep.py::test_the_documented_lockstep_controller_runs_as_printed',
)


def pytest_collection_modifyitems(config, items):
    if not os.environ.get('CAPSULE_QUICK'):
        return
    keep = [i for i in items if i.path.name in QUICK_MODULES or i.nodeid in QUICK_SMOKE]
    config.hook.pytest_deselected(items=[i for i in items if i not in keep])
    items[:] = keep
