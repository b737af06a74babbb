"""Real-time pacing and recorder back-pressure of the simulator's publishing loop (ROS-free).

Two independent rules decide when the loop may publish the next tick ``t``:

* :class:`Pacer` (``real_time_factor`` > 0): absolute deadlines,
  ``wall = anchor_wall + (t - anchor_sim) / rtf``.  After a stall the loop
  catches up at full speed, so the factor over a run stays exact; a tick later
  than ``max_lateness`` re-anchors instead (an *overrun*), so a long stall is
  not followed by a burst.
* :class:`BackPressure` (a recorder reports ``capsule_recorder/progress``,
  the latest ``/clock`` it has taken and handed to its writer): the loop may
  publish tick ``t`` while ``t <= progress + lead`` publish periods.  The lead
  is a *window* of ticks in flight, so the speed is bound by the recorder's
  throughput, not by the latency of one round trip; the publishers keep at
  least that many messages (keep-last history), so nothing in the window can be
  overwritten before the recorder has taken it.  Policy ``wait`` (default)
  slows the simulation down and loses nothing; ``drop`` never waits (real time
  is kept, the recorder drops and counts what it missed).

Times are passed in (``now`` in wall seconds, ``t_ns`` in simulation
nanoseconds), so everything here is unit-testable without DDS or sleeping.
"""
from __future__ import annotations

import array
from dataclasses import dataclass

__all__ = ['Pacer', 'BackPressure', 'KeepUpReport', 'POLICIES', 'WAIT', 'DROP']

NS = 1_000_000_000
WAIT = 'wait'
DROP = 'drop'
#: back-pressure policies: slow down and lose nothing / keep real time, the recorder drops
POLICIES = (WAIT, DROP)


class Pacer:
    """Absolute-deadline pacing of ticks at ``rtf`` sim seconds per wall second (0: off)."""

    def __init__(self, rtf: float = 1.0, max_lateness: float = 0.5, settle: float = 1.0,
                 keep: int = 2_000_000) -> None:
        self.rtf = float(rtf)
        self.max_lateness = max_lateness
        self.settle = settle          #: lateness is recorded from this many sim seconds after an anchor
        self.overruns = 0             #: ticks later than max_lateness (schedule re-anchored)
        self.lateness = array.array('d')   #: publish time - deadline [s] of each paced tick
        self._keep = keep
        self._anchor: tuple[float, int] | None = None
        self._deadline = 0.0

    def set_rtf(self, rtf: float) -> None:
        self.rtf = float(rtf)
        self.reanchor()

    def reanchor(self) -> None:
        """The next tick sets a new anchor (after a pause, a step, a reset, a new factor)."""
        self._anchor = None

    def delay(self, t_ns: int, now: float) -> float:
        """Wall seconds until tick ``t_ns`` is due (<= 0: publish it now; always 0 with rtf 0)."""
        if self.rtf <= 0.0:
            return 0.0
        if self._anchor is None:
            self._anchor = (now, t_ns)
        wall0, sim0 = self._anchor
        self._deadline = wall0 + (t_ns - sim0) * 1e-9 / self.rtf
        d = self._deadline - now
        if d < -self.max_lateness:
            self.overruns += 1
            self._anchor = (now, t_ns)
            self._deadline = now
            return 0.0
        return d

    def published(self, t_ns: int, now: float) -> None:
        """Tick ``t_ns`` (whose :meth:`delay` was asked last) went out at ``now``."""
        if self.rtf > 0.0 and self._anchor is not None and len(self.lateness) < self._keep \
                and (t_ns - self._anchor[1]) * 1e-9 >= self.settle:
            self.lateness.append(now - self._deadline)


@dataclass
class KeepUpReport:
    """The recorder held the simulation below the real-time factor asked over one window."""

    rtf: float          #: real-time factor reached over the window
    target: float       #: real-time factor asked
    waited: float       #: fraction of the window spent waiting for the recorder
    window: float       #: wall seconds

    def message(self, recorder: str, policy: str) -> str:
        how = ('slowing down so that nothing is lost (backpressure:=drop keeps real time, the '
               'recorder then drops and counts what it missed)') if policy == WAIT else \
            'the recorder drops what it cannot take'
        return (f'{recorder} cannot keep up: real-time factor {self.rtf:.3f} of {self.target:g} over the last '
                f'{self.window:.1f} s, {100 * self.waited:.0f} % of it waiting for {recorder}; {how}')


class BackPressure:
    """How far ahead of the recorder's progress the loop may publish.

    ``lead`` ticks (0: off); ``policy`` :data:`WAIT` or :data:`DROP`; a recorder
    that reported nothing new for ``stale`` s while the loop waits for it is not
    waited for any more (it may not record ``/clock`` at all).
    """

    def __init__(self, lead: int, policy: str = WAIT, stale: float = 5.0, window: float = 2.0,
                 tolerance: float = 0.01) -> None:
        if policy not in POLICIES:
            raise ValueError(f'back-pressure policy must be one of {", ".join(POLICIES)}, got {policy!r}')
        self.lead = int(lead)
        self.policy = policy
        self.stale = stale
        self.present = False          #: a recorder publishes progress
        self.progress_ns = -1         #: latest progress of this epoch
        self._seen = 0.0              #: wall time of the last change of progress
        self.waited = 0.0             #: wall seconds spent waiting, in total
        self.given_up = 0             #: times the loop stopped waiting for a silent recorder
        self._giving_up = False       #: in such a stretch now (until the recorder reports again)
        self._blocked_at: float | None = None
        # keep-up monitor (real-time mode)
        self.window = window
        self.tolerance = tolerance
        self._win: tuple[float, int, float] | None = None   # wall, sim ns, waited at the window start

    # ------------------------------------------------------------------ inputs
    def reset(self, now: float) -> None:
        """A new epoch (simulation reset): progress of the old one says nothing."""
        self.progress_ns = -1
        self._seen = now
        self._blocked_at = None
        self._win = None

    def recorder_present(self, present: bool, now: float, published_ns: int = -1) -> None:
        """Whether a recorder publishes progress (checked on the graph); ``published_ns``: the last
        tick published.  A recorder that joins a running simulation cannot record what went out
        before it came: the window starts at the last tick published, not at its first report,
        which it could only make after the next /clock (the loop held that back for
        :attr:`stale` seconds: a 5 s freeze of a real-time run)."""
        if present and not self.present:
            self._seen = now           # a new recorder: give it time to report
            self.progress_ns = max(self.progress_ns, published_ns)
        self.present = present

    def report(self, t_ns: int, now: float, clock_max_ns: int) -> None:
        """The recorder took ``/clock`` ``t_ns``; ``clock_max_ns`` is the latest /clock published.

        A report ahead of every /clock published in this epoch is from before a reset and ignored.
        """
        if t_ns > clock_max_ns:
            return
        if not self.present:
            self._seen = now
        self.present = True
        if t_ns != self.progress_ns:
            self.progress_ns = t_ns
            self._seen = now
            self._giving_up = False

    # ------------------------------------------------------------------ decisions
    def active(self) -> bool:
        return self.lead > 0 and self.policy == WAIT and self.present

    def allows(self, t_ns: int, period_ns: float, now: float) -> bool:
        """May tick ``t_ns`` be published now?  (Accounts the time the loop waits.)"""
        ok = not self.active() or self.progress_ns >= t_ns - self.lead * period_ns
        if not ok and now - self._seen > self.stale:
            ok = True
            if not self._giving_up:      # counted once per silent stretch (the runner says so)
                self._giving_up = True
                self.given_up += 1
        if ok:
            if self._blocked_at is not None:
                self.waited += now - self._blocked_at
                self._blocked_at = None
        elif self._blocked_at is None:
            self._blocked_at = now
        return ok

    def caught_up(self, published_ns: int) -> bool:
        """The recorder has taken everything up to ``published_ns`` (or is not there)."""
        return not self.present or self.progress_ns >= published_ns

    def keep_up(self, t_ns: int, now: float, target_rtf: float) -> KeepUpReport | None:
        """Call after each published tick in real-time mode: a report at the end of a window in
        which the recorder held the simulation more than ``tolerance`` below ``target_rtf``."""
        if target_rtf <= 0.0 or not self.active():
            self._win = None
            return None
        waited = self.waited + (now - self._blocked_at if self._blocked_at is not None else 0.0)
        if self._win is None:
            self._win = (now, t_ns, waited)
            return None
        wall0, sim0, waited0 = self._win
        span = now - wall0
        if span < self.window:
            return None
        self._win = (now, t_ns, waited)
        rtf = (t_ns - sim0) * 1e-9 / span
        share = (waited - waited0) / span
        shortfall = 1.0 - rtf / target_rtf
        # the recorder is to blame when the time spent waiting for it explains most of the shortfall
        if shortfall > self.tolerance and share > 0.5 * shortfall:
            return KeepUpReport(rtf, target_rtf, share, span)
        return None
