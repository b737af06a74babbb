"""``F_e`` against time from the ``coil/force`` messages the simulator receives.

A message says "F_e = value from ``stamp`` on" (integer nanoseconds, the
resolution of ROS stamps, so comparisons are exact).  The latest stamp
received is the *horizon*: with the handshake on (``coil_sync``) the simulator
never integrates past it, so the force is known exactly whatever the
real-time factor.
"""
from __future__ import annotations

import bisect

import numpy as np

__all__ = ['ForceSchedule', 'MAX_AHEAD_NS']

#: a stamp further than this ahead of the simulation time is from another clock (a wall-clock or
#: foreign publisher, a stamp of 2^31 - 1 s): taken, it would move the handshake horizon so far
#: that the simulation runs on without its driver.  The coil driver is never this far ahead (its
#: next edge is at most one period, 1000 s at the lowest frequency, or ``lookahead`` <= 100 s away).
MAX_AHEAD_NS = 3600 * 1_000_000_000


class ForceSchedule:
    """Piecewise-constant ``F_e(t)`` ("value holds from stamp on") with a handshake horizon.

    After :meth:`reset` with ``epoch_ns`` the schedule ignores everything until
    a message stamped at exactly the epoch time arrives, so messages still in
    flight from before a reset cannot leak into the new run.
    """

    def __init__(self, strict: bool = False) -> None:
        self.reset(epoch_ns=None)
        self.late_count = 0
        self.foreign_count = 0
        self.stale_count = 0
        #: the handshake is on (``coil_sync``): a stamp before the simulation time is *stale* and
        #: ignored.  The simulation only got past it because a later stamp had arrived, and the
        #: driver publishes in stamp order, so such a message is a re-send (the driver re-sends its
        #: wave from 0 while /clock stays at 0, and a subscription queues those re-sends while
        #: the simulator loads) or another publisher's, never news.  Without the handshake
        #: (False) a past stamp is *late*: applied at once and counted.
        self.strict = strict

    def reset(self, epoch_ns: int | None) -> None:
        self.times: list[int] = []
        self.values: list[float] = []
        self.horizon_ns = -1
        self.epoch_ns = epoch_ns  # None: accept everything

    def receive(self, stamp_ns: int, value: float, now_ns: int) -> str:
        """Add one message; returns 'ok', 'late' (stamp before now: applied at now), 'stale'
        (stamp before now with :attr:`strict`: ignored), 'ignored' (before the epoch message after
        a reset), 'duplicate' (a past edge known already, re-sent: no effect) or 'foreign' (more
        than :data:`MAX_AHEAD_NS` ahead: refused)."""
        if stamp_ns > now_ns + MAX_AHEAD_NS:
            self.foreign_count += 1
            return 'foreign'
        if self.epoch_ns is not None:
            if stamp_ns != self.epoch_ns:
                return 'ignored'
            self.epoch_ns = None
        status = 'ok'
        if stamp_ns < now_ns:
            i = bisect.bisect_right(self.times, stamp_ns) - 1
            if i >= 0 and self.times[i] == stamp_ns and self.values[i] == value:
                return 'duplicate'   # an edge re-sent that is known already: nothing new
            if self.strict:
                self.stale_count += 1
                return 'stale'
            status = 'late'
            self.late_count += 1
            stamp_ns = now_ns
        i = bisect.bisect_left(self.times, stamp_ns)
        if i < len(self.times) and self.times[i] == stamp_ns:
            self.values[i] = value            # same stamp: the latest message wins
        else:
            self.times.insert(i, stamp_ns)
            self.values.insert(i, value)
        if status == 'ok' or stamp_ns > self.horizon_ns:
            self.horizon_ns = max(self.horizon_ns, stamp_ns)
        return status

    @property
    def waiting_epoch(self) -> bool:
        return self.epoch_ns is not None

    def value_at(self, t_ns: int) -> float:
        i = bisect.bisect_right(self.times, t_ns) - 1
        return self.values[i] if i >= 0 else 0.0

    def values_at(self, t_ns: np.ndarray) -> np.ndarray:
        if not self.times:
            return np.zeros(len(t_ns))
        idx = np.searchsorted(np.asarray(self.times, dtype=np.int64), t_ns, side='right') - 1
        vals = np.asarray(self.values)
        return np.where(idx >= 0, vals[np.maximum(idx, 0)], 0.0)

    def next_after(self, t_ns: int) -> int | None:
        i = bisect.bisect_right(self.times, t_ns)
        return self.times[i] if i < len(self.times) else None

    def known_at(self, t_ns: int) -> bool:
        """The force at ``t_ns`` is determined (handshake): a stamp >= t_ns has arrived."""
        return self.horizon_ns >= t_ns

    def prune(self, t_ns: int) -> None:
        """Forget changes before the one in effect at ``t_ns``."""
        i = bisect.bisect_right(self.times, t_ns) - 1
        if i > 0:
            del self.times[:i]
            del self.values[:i]
