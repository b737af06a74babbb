"""Child ROS processes, in one place: their environment, their domain, their parameters, their stop.

Used by the launcher (``capsule-ros run``) and by the pytest plugin
(:mod:`capsule_ros.testing`).  Every child runs with
``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` and the domain it is given, so DDS
never leaves this machine.
"""
from __future__ import annotations

import itertools
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Any, Mapping, Sequence

from .paths import ament_prefix_path

__all__ = ['child_env', 'fresh_domain_id', 'pick_domain_id', 'param_text', 'param_args',
           'node_command', 'NodeProcess']

#: domain ids :func:`fresh_domain_id` hands out (``CAPSULE_ROS_DOMAIN_RANGE=lo-hi`` to change).  Every
#: range here stays at or below 101, as the ROS docs advise for Linux: the ports of domain d are
#: 7400 + 250 d + ..., and from d = 102 on they fall inside the ephemeral port range (32768-60999),
#: where any process's passing socket (DDS's own send sockets among them) may hold one of them.
DOMAIN_RANGE = (10, 69)
#: where :func:`pick_domain_id` looks by default (the launcher, the demo)
PICK_RANGE = (10, 101)
_domain_counter = itertools.count()


def _domain_in_use(domain: int) -> bool:
    """A participant of ``domain`` on this host holds its unicast discovery port (RTPS: 7410 + 250 d + 2 i)."""
    for i in range(4):
        port = 7400 + 250 * domain + 10 + 2 * i
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            s.bind(('127.0.0.1', port))
        except OSError:
            return True
        finally:
            s.close()
    return False


def _first_free(lo: int, hi: int, start: int) -> int:
    """The first domain in [lo, hi] from offset ``start`` on (cyclically) whose ports look free."""
    n = hi - lo + 1
    for k in range(n):
        d = lo + (start + k) % n
        if not _domain_in_use(d):
            return d
    return lo + start % n


def fresh_domain_id() -> int:
    """A ROS_DOMAIN_ID for one run: from the pid and a counter, so parallel runs differ, skipping
    domains another participant on this host uses already."""
    lo, hi = DOMAIN_RANGE
    spec = os.environ.get('CAPSULE_ROS_DOMAIN_RANGE')
    if spec:
        lo, hi = (int(v) for v in spec.split('-', 1))
    return _first_free(lo, hi, os.getpid() * 7 + next(_domain_counter))


def pick_domain_id(lo: int = PICK_RANGE[0], hi: int = PICK_RANGE[1]) -> int:
    """A domain id in [lo, hi] whose discovery ports look free, starting from a pid-based offset."""
    return _first_free(lo, hi, os.getpid())


def child_env(domain_id: int, extra: Mapping[str, str] | None = None) -> dict[str, str]:
    """Environment of a child ROS process: its domain, loopback discovery only, unbuffered output."""
    env = dict(os.environ)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env['ROS_DOMAIN_ID'] = str(domain_id)
    env.pop('ROS_LOCALHOST_ONLY', None)   # deprecated; conflicts with the discovery range
    env['PYTHONUNBUFFERED'] = '1'
    env['AMENT_PREFIX_PATH'] = ament_prefix_path()
    if extra:
        env.update(extra)
    return env


def param_text(value: Any) -> str:
    """A parameter value as ``-p name:=value`` text (YAML, as rcl parses it)."""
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


def node_command(executable: str, args: Sequence[str] = ()) -> list[str]:
    """The command line of a capsule_ros executable, by module (a venv and a colcon install alike)."""
    return [sys.executable, '-m', f'capsule_ros.nodes.{executable}', *args]


class NodeProcess:
    """A child process in a session of its own; :meth:`stop` ends it for sure.

    Output goes to ``log_dir/<name>-<ns>.out`` and ``.err``, or to
    ``log_dir/<log_name>`` (both streams) when ``log_name`` is given, or to this
    terminal when ``log_dir`` is None.
    """

    def __init__(self, name: str, cmd: Sequence[str], log_dir: Path | None, env: dict[str, str],
                 cwd: str | os.PathLike | None = None, log_name: str | None = None) -> None:
        self.name = name
        self.cmd = list(cmd)
        self.out_path = self.err_path = None
        self._files = []
        out = err = None
        if log_dir is not None:
            log_dir = Path(log_dir)
            log_dir.mkdir(parents=True, exist_ok=True)
            if log_name:
                self.out_path = log_dir / log_name
                out = open(self.out_path, 'wb')
                err = subprocess.STDOUT
                self._files = [out]
            else:
                stem = f'{name}-{time.monotonic_ns()}'
                self.out_path, self.err_path = log_dir / f'{stem}.out', log_dir / f'{stem}.err'
                out, err = open(self.out_path, 'wb'), open(self.err_path, 'wb')
                self._files = [out, err]
        self.proc = subprocess.Popen(self.cmd, cwd=str(cwd) if cwd else None, env=env,
                                     stdout=out, stderr=err, stdin=subprocess.DEVNULL,
                                     start_new_session=True)

    @classmethod
    def node(cls, name: str, args: Sequence[str], log_dir: Path | None, env: dict[str, str],
             module: str | None = None, cwd: str | os.PathLike | None = None,
             log_name: str | None = None) -> 'NodeProcess':
        """Start a capsule_ros executable (``module`` to run another one)."""
        cmd = [sys.executable, '-m', module, *args] if module else node_command(name, args)
        return cls(name, cmd, log_dir, env, cwd, log_name)

    @property
    def pid(self) -> int:
        return self.proc.pid

    @property
    def returncode(self) -> int | None:
        return self.proc.returncode

    def alive(self) -> bool:
        return self.proc.poll() is None

    def output(self) -> str:
        """What the process printed (stdout then stderr), also after :meth:`stop`."""
        for fh in self._files:
            if not fh.closed:
                fh.flush()
        return ''.join(p.read_text(errors='replace') for p in (self.out_path, self.err_path) if p)

    def wait(self, timeout: float) -> int:
        return self.proc.wait(timeout=timeout)

    def stop(self, timeout: float = 8.0) -> int:
        """SIGINT (a clean exit), then SIGTERM, then SIGKILL of the process group; the exit code."""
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
        for fh in self._files:
            fh.close()
        return self.proc.returncode
