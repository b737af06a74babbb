"""Refused inputs, counted per kind and said at a bounded rate (ROS-free).

A flood of bad messages must cost little and must not flood the log, yet every *kind* of refusal
must be named the first time it happens: a throttle per call site (rclpy's) would hide a second,
different fault behind the first.  :class:`Refusals` counts each kind and says when to log: the
first of a kind at once, then at most once per ``interval`` seconds, with the count.
"""
from __future__ import annotations

__all__ = ['Refusals']


class Refusals:
    """Counts per kind; :meth:`note` returns the kind's count when it is time to say it, else None."""

    def __init__(self, interval: float = 1.0) -> None:
        self.interval = float(interval)
        self.counts: dict[str, int] = {}
        self._said: dict[str, float] = {}

    def note(self, kind: str, now: float) -> int | None:
        n = self.counts[kind] = self.counts.get(kind, 0) + 1
        last = self._said.get(kind)
        if last is not None and now - last < self.interval:
            return None
        self._said[kind] = now
        return n

    @property
    def total(self) -> int:
        return sum(self.counts.values())
