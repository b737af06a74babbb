"""ROS-free pacing rules of the simulator loop (capsule_ros.sim.pacing): no DDS, no sleeping.

Wall times are passed in, so every figure here is exact arithmetic, not a measurement.
"""
from __future__ import annotations

import collections

import pytest

from capsule_ros.sim.pacing import DROP, WAIT, BackPressure, Pacer

MS = 1_000_000          # ns
PERIOD = 1_000_000.0    # 1 kHz ticks [ns]


# --------------------------------------------------------------------------- Pacer
def test_pacer_off_never_waits():
    p = Pacer(0.0)
    assert all(p.delay(k * MS, 100.0 + k) == 0.0 for k in range(5))
    p.published(3 * MS, 1.0)
    assert len(p.lateness) == 0


def test_pacer_absolute_deadlines_and_catch_up():
    p = Pacer(1.0, max_lateness=2.0, settle=0.0)
    assert p.delay(0, 10.0) == 0.0                      # the first tick anchors
    assert p.delay(5 * MS, 10.0) == pytest.approx(0.005)
    # a stall of 0.3 s: the next ticks are due at once (negative delay), none re-anchors ...
    assert p.delay(6 * MS, 10.306) == pytest.approx(-0.300)
    p.published(6 * MS, 10.306)
    assert p.lateness[-1] == pytest.approx(0.300)
    # ... so catching up keeps the schedule: tick 400 ms is still due at 10.4 s
    assert p.delay(400 * MS, 10.35) == pytest.approx(0.05)
    assert p.overruns == 0


def test_pacer_factor_scales_wall_time_and_a_change_reanchors():
    p = Pacer(2.0)
    p.delay(0, 0.0)
    assert p.delay(100 * MS, 0.0) == pytest.approx(0.05)   # 0.1 s of sim in 0.05 s of wall
    p.set_rtf(0.5)
    assert p.delay(100 * MS, 1.0) == 0.0                  # new anchor at the next tick
    assert p.delay(200 * MS, 1.0) == pytest.approx(0.2)


def test_pacer_long_stall_is_an_overrun_not_a_burst():
    p = Pacer(1.0, max_lateness=2.0)
    p.delay(0, 0.0)
    assert p.delay(10 * MS, 5.0) == 0.0                   # 4.99 s late: give up, re-anchor
    assert p.overruns == 1
    assert p.delay(20 * MS, 5.0) == pytest.approx(0.010)  # the schedule goes on from there


def test_pacer_lateness_only_after_settling():
    p = Pacer(1.0, settle=1.0)
    p.delay(0, 0.0)
    p.delay(500 * MS, 0.6)
    p.published(500 * MS, 0.6)
    assert len(p.lateness) == 0
    p.delay(1500 * MS, 1.502)
    p.published(1500 * MS, 1.503)
    assert list(p.lateness) == [pytest.approx(0.003)]


# --------------------------------------------------------------------------- BackPressure
def test_backpressure_window_and_who_is_waited_for():
    bp = BackPressure(lead=250)
    assert bp.allows(10_000 * MS, PERIOD, 0.0), 'no recorder: never waits'
    bp.recorder_present(True, 0.0)
    bp.report(100 * MS, 0.0, clock_max_ns=400 * MS)
    assert bp.allows(350 * MS, PERIOD, 0.0)            # 250 ticks ahead: inside the window
    assert not bp.allows(351 * MS, PERIOD, 0.0)
    bp.report(101 * MS, 0.1, clock_max_ns=400 * MS)
    assert bp.allows(351 * MS, PERIOD, 0.1)
    assert bp.waited == pytest.approx(0.1)
    bp.lead = 0
    assert bp.allows(10_000 * MS, PERIOD, 0.2), 'lead 0: off'


def test_backpressure_drop_policy_never_waits():
    bp = BackPressure(lead=5, policy=DROP)
    bp.report(0, 0.0, clock_max_ns=0)
    assert bp.present and bp.allows(10_000 * MS, PERIOD, 0.0)
    bp.policy = WAIT
    assert not bp.allows(10_000 * MS, PERIOD, 0.0)
    with pytest.raises(ValueError, match='policy'):
        BackPressure(lead=5, policy='sometimes')


def test_backpressure_stale_recorder_and_old_epoch():
    bp = BackPressure(lead=8, stale=5.0)
    bp.report(100 * MS, 0.0, clock_max_ns=200 * MS)
    assert not bp.allows(200 * MS, PERIOD, 4.9)
    assert bp.given_up == 0
    assert bp.allows(200 * MS, PERIOD, 5.1), 'nothing new for 5 s: not waited for any more'
    assert bp.allows(201 * MS, PERIOD, 5.2) and bp.given_up == 1, 'one silent stretch, counted once'
    bp.report(190 * MS, 5.3, clock_max_ns=201 * MS)   # it reports again: waited for again
    assert not bp.allows(202 * MS, PERIOD, 5.4) and bp.allows(202 * MS, PERIOD, 10.4)
    assert bp.given_up == 2, 'a second silent stretch'
    bp.reset(10.0)                                   # a simulation reset: a new epoch
    assert bp.progress_ns == -1
    bp.report(150 * MS, 10.0, clock_max_ns=0)        # ahead of every /clock since the reset: old
    assert bp.progress_ns == -1
    assert not bp.allows(9 * MS, PERIOD, 10.1)
    bp.report(1 * MS, 10.2, clock_max_ns=5 * MS)
    assert bp.allows(9 * MS, PERIOD, 10.2) and bp.caught_up(1 * MS) and not bp.caught_up(2 * MS)


def test_backpressure_is_bound_by_throughput_not_latency():
    """A recorder taking 2000 ticks/s whose reports reach the simulator 20 ms late: a window of
    250 ticks runs at the recorder's rate; a window of 8 at 8 ticks per round trip (400/s)."""
    def rate(lead: int) -> float:
        bp = BackPressure(lead=lead)
        bp.recorder_present(True, 0.0)
        dt, latency, take_rate = 1e-4, 0.020, 2000.0
        published = taken = -1
        reports: collections.deque = collections.deque()
        now, at_1s = 0.0, None
        while now < 2.0:
            if at_1s is None and now >= 1.0:
                at_1s = published
            taken = min(published, taken + take_rate * dt)        # the recorder takes what came
            reports.append((now + latency, int(taken)))
            while reports and reports[0][0] <= now:
                bp.report(reports.popleft()[1] * MS, now, clock_max_ns=max(published, 0) * MS)
            while published < 20_000 and bp.allows((published + 1) * MS, PERIOD, now):
                published += 1                                    # a simulator far faster than that
                if published % 20 == 0:
                    break
            now += dt
        return (published - at_1s) / (now - 1.0)     # steady state: the second second

    assert rate(250) == pytest.approx(2000.0, rel=0.05)
    assert rate(8) == pytest.approx(8 / 0.020, rel=0.15)


def test_keep_up_report_only_when_the_recorder_explains_the_shortfall():
    bp = BackPressure(lead=10, window=2.0)
    bp.recorder_present(True, 0.0)
    bp.report(0, 0.0, clock_max_ns=0)
    assert bp.keep_up(0, 0.0, 1.0) is None                # opens the window
    # one second of waiting for the recorder in a 2 s window that reached 1.0 s of sim time
    assert not bp.allows(11 * MS, PERIOD, 0.5)
    bp.report(10 * MS, 1.5, clock_max_ns=10 * MS)
    assert bp.allows(11 * MS, PERIOD, 1.5)
    report = bp.keep_up(1000 * MS, 2.0, 1.0)
    assert report is not None and report.rtf == pytest.approx(0.5) and report.waited == pytest.approx(0.5)
    text = report.message('capsule_recorder', WAIT)
    assert 'capsule_recorder cannot keep up' in text and '0.500' in text and 'backpressure:=drop' in text
    # slow for another reason (2 % waiting, 19 % short): not the recorder's fault
    assert not bp.allows(1011 * MS, PERIOD, 2.0)
    bp.report(1010 * MS, 2.04, clock_max_ns=1010 * MS)
    bp.allows(1011 * MS, PERIOD, 2.04)
    assert bp.keep_up(2620 * MS, 4.0, 1.0) is None
    assert bp.keep_up(5000 * MS, 6.0, 0.0) is None         # as fast as possible: no target


def test_a_recorder_joining_a_running_simulation_does_not_freeze_it():
    """Issue O: a recorder that joined a real-time run at t = 5 s froze it for 5.00 s (no /clock):
    the window waited for its first progress, which it could send only after the next /clock.
    The window of a joining recorder starts at the last tick published."""
    bp = BackPressure(lead=250, stale=5.0)
    assert bp.allows(5_000 * MS, PERIOD, 100.0)                  # no recorder yet
    bp.recorder_present(True, 100.0, published_ns=5_000 * MS)   # one appears on the graph
    assert bp.allows(5_001 * MS, PERIOD, 100.0) and bp.allows(5_250 * MS, PERIOD, 100.0)
    assert not bp.allows(5_251 * MS, PERIOD, 100.0), 'the window still holds the run for the recorder'
    bp.report(5_100 * MS, 100.1, clock_max_ns=5_250 * MS)
    assert bp.allows(5_350 * MS, PERIOD, 100.1)
    # a recorder there from the start (wait_for_recorder): nothing published, nothing changes
    start = BackPressure(lead=250)
    start.recorder_present(True, 0.0, published_ns=-1)
    assert start.progress_ns == -1 and not start.allows(300 * MS, PERIOD, 0.0)
