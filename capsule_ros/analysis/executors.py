"""Where sweep tasks run: this process, a local process pool, or a Dask cluster.

``--scheduler`` of the sweep subcommands (:func:`parse_scheduler`):

* ``tcp://HOST:PORT`` (or any Dask address: ``tls://``, ``inproc://``...): an existing
  cluster (``dask scheduler`` / ``dask worker``, or any deployment).  Workers need
  capsule_ros installed; each builds or loads its own resistance maps
  (``$CAPSULE_ROS_CACHE`` on the worker).
* ``local:N``: a Dask ``LocalCluster`` of N single-threaded worker processes on this
  machine, every server bound to 127.0.0.1, without a dashboard, only errors logged;
  closed at the end.

Without a scheduler: ``jobs`` worker processes (``ProcessPoolExecutor``), or this process
for ``jobs = 1``.  :func:`open_executor` is a context manager that closes what it opened.
"""
from __future__ import annotations

import logging
import os
import re
import warnings
from concurrent.futures import Executor, ProcessPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Iterator

from ..model.params import ParameterError

__all__ = ['Scheduler', 'parse_scheduler', 'check_jobs', 'open_executor', 'max_local_workers']

_ADDRESS = re.compile(r'^(tcp|tls|ucx|inproc|ws|wss)://[^\s/]+$')


def max_local_workers() -> int:
    """Most worker processes on this machine: 4 per core (more only add overhead)."""
    return 4 * (os.cpu_count() or 1)


@dataclass(frozen=True)
class Scheduler:
    """A parsed ``--scheduler``: ``local`` workers, or the ``address`` of a cluster."""

    address: str | None = None
    local: int = 0

    def __str__(self) -> str:
        return f'local:{self.local}' if self.local else str(self.address)


def check_jobs(jobs: int) -> int:
    """``jobs`` worker processes (0: the core count), refused beyond :func:`max_local_workers`."""
    cap = max_local_workers()
    if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 0 or jobs > cap:
        raise ParameterError(f'jobs = {jobs!r} must be 0 (the core count) .. {cap} (4 per core on '
                             'this machine; use --scheduler for a cluster)')
    return jobs or (os.cpu_count() or 1)


def parse_scheduler(text: str) -> Scheduler:
    """``local:N`` or a Dask scheduler address ``tcp://HOST:PORT``."""
    if text.startswith('local:'):
        try:
            n = int(text[6:])
        except ValueError:
            raise ParameterError(f'--scheduler {text!r}: local:N needs a number of workers') from None
        if not 1 <= n <= max_local_workers():
            raise ParameterError(f'--scheduler {text!r}: N must be 1 .. {max_local_workers()} '
                                 '(4 per core on this machine)')
        return Scheduler(local=n)
    if _ADDRESS.match(text):
        port = text.rsplit(':', 1)[-1] if text.count(':') >= 2 else ''
        if port and not (port.isdigit() and 0 < int(port) < 65536):
            raise ParameterError(f'--scheduler {text!r}: bad port {port!r}')
        return Scheduler(address=text)
    raise ParameterError(f'--scheduler {text!r}: expected tcp://HOST:PORT (a Dask scheduler) '
                         'or local:N')


@contextmanager
def open_executor(scheduler: Scheduler | None = None, jobs: int = 1,
                  connect_timeout: float = 30.0) -> Iterator[tuple[Executor | None, str]]:
    """``(executor, description)``; the executor is None for one job in this process."""
    if scheduler is None:
        jobs = check_jobs(jobs)
        if jobs == 1:
            yield None, 'this process'
            return
        with ProcessPoolExecutor(max_workers=jobs) as ex:
            yield ex, f'{jobs} processes'
        return
    from dask.distributed import Client, LocalCluster
    if scheduler.local:
        with warnings.catch_warnings():
            # its HTTP server (health, metrics) takes another loopback port when 8787 is taken
            warnings.filterwarnings('ignore', message='Port 8787 is already in use')
            cluster = LocalCluster(n_workers=scheduler.local, threads_per_worker=1,
                                   processes=True, host='127.0.0.1', dashboard_address=None,
                                   silence_logs=logging.ERROR)
        with cluster, Client(cluster) as client:
            n = scheduler.local
            yield client.get_executor(pure=False), \
                f'a local Dask cluster of {n} worker{"s" if n > 1 else ""}'
        return
    try:
        client = Client(scheduler.address, timeout=connect_timeout)
    except (OSError, TimeoutError) as exc:
        raise ParameterError(f'--scheduler {scheduler.address}: cannot connect: {exc}') from None
    with client:
        n = len(client.nthreads())
        yield client.get_executor(pure=False), f'the Dask cluster at {scheduler.address} ({n} workers now)'
