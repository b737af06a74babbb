"""CPU load beside a test or a benchmark: the busy loops every figure "under load" is measured with."""
from __future__ import annotations

import subprocess
import sys

__all__ = ['BusyLoops']


class BusyLoops:
    """``n`` CPU-bound processes (``python -c 'while True: pass'``) while the context is open."""

    def __init__(self, n: int = 2) -> None:
        self.n = n
        self.procs: list[subprocess.Popen] = []

    def __enter__(self) -> 'BusyLoops':
        self.procs = [subprocess.Popen([sys.executable, '-c', 'while True: pass']) for _ in range(self.n)]
        return self

    def __exit__(self, *exc: object) -> None:
        for p in self.procs:
            p.kill()
        for p in self.procs:
            p.wait()
