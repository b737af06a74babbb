"""Small helpers several test modules share (fixtures are in conftest.py)."""
from __future__ import annotations

import csv
import signal
from contextlib import contextmanager
from typing import Any, Iterator

#: a cheap critical-force search (60 periods per value, 1 mN steps): about 0.1 s per point with
#: the map cached
QUICK = ['--pd-from', '0.015', '--pd-to', '0.04', '--pd-step', '0.001', '--periods', '60',
         '--record', '10', '--quiet']
#: columns of a sweep CSV that depend on the machine, not on the results
TIMING_COLUMNS = ('wall_s', 'cpu_s')


@contextmanager
def time_bound(seconds: float) -> Iterator[None]:
    """TimeoutError if the block runs longer than ``seconds`` (a hang is a failure, not a stuck
    test run).  Main thread only (SIGALRM)."""
    def _alarm(signum, frame):  # noqa: ARG001
        raise TimeoutError(f'more than {seconds} s: a hang')
    old = signal.signal(signal.SIGALRM, _alarm)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)


def cli_main(*args: Any) -> int:
    """``capsule-ros ARGS...`` in this process; its exit code."""
    from capsule_ros.cli import main
    return main([str(a) for a in args])


def csv_rows(path) -> list[dict[str, str]]:
    with open(path, newline='') as fh:
        return list(csv.DictReader(fh))


def without_timing(rows: list[dict[str, str]]) -> list[dict[str, str]]:
    """Rows of a sweep CSV without the machine-dependent columns (:data:`TIMING_COLUMNS`)."""
    return [{k: v for k, v in r.items() if k not in TIMING_COLUMNS} for r in rows]
