"""The coil driver's edge schedule (capsule_ros.sim.wave): properties over the whole input space."""
from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from capsule_ros.model.excitation import MAX_STAMP_NS, NS, edge_ns
from capsule_ros.model.params import ParameterError
from capsule_ros.sim.wave import MAX_AMPLITUDE, MAX_FREQUENCY, MIN_FREQUENCY, Wave, WaveSchedule, check_value

amplitudes = st.floats(0.0, MAX_AMPLITUDE)
frequencies = st.floats(MIN_FREQUENCY, MAX_FREQUENCY)
duties = st.floats(1e-6, 1 - 1e-6)
any_floats = st.floats(allow_nan=True, allow_infinity=True, allow_subnormal=True) | st.integers(-10**30, 10**30)


@settings(max_examples=300, deadline=None)
@given(amplitudes, frequencies, duties, st.integers(0, 10**12), st.floats(1e-4, 2.0))
def test_edges_are_ordered_from_the_period_index_and_alternate(amp, freq, duty, start_ns, span):
    ws = WaveSchedule(Wave(amp, freq, duty))
    ws.restart(start_ns)
    now, out = start_ns, []
    end = start_ns + round(span * NS)
    while now < end and len(out) < 4000:
        out += ws.extend(now, lookahead_ns=NS // 4, max_ahead=8)
        now = max(now + 1, out[-1][0]) if out else now + 1
    stamps = [t for t, _ in out]
    assert stamps == sorted(stamps) and len(set(stamps)) == len(stamps)
    assert all(0 <= t <= MAX_STAMP_NS for t in stamps)
    if amp > 0:
        vals = [v for _, v in out]
        assert set(vals) <= {amp, 0.0}
        assert all(a != b for a, b in zip(vals, vals[1:]))       # rise, fall, rise, ...
        for k, (t, _v) in enumerate(out):                          # eq. (28) from the index
            n = k // 2
            assert t == edge_ns(start_ns, n, freq, duty, falling=bool(k % 2))
    else:
        assert all(v == 0.0 for _, v in out)                      # held at 0


@settings(max_examples=500, deadline=None)
@given(st.sampled_from(['amplitude', 'frequency', 'duty_cycle']), any_floats)
def test_check_value_accepts_exactly_the_documented_ranges(name, value):
    ok = (isinstance(value, (int, float)) and math.isfinite(value) and {
        'amplitude': 0.0 <= value <= MAX_AMPLITUDE,
        'frequency': MIN_FREQUENCY <= value <= MAX_FREQUENCY,
        'duty_cycle': 0.0 < value < 1.0}[name])
    if ok:
        assert check_value(name, value) == float(value)
    else:
        with pytest.raises(ParameterError, match=name):
            check_value(name, value)


@pytest.mark.parametrize('freq', [1e-308, 5e-324, 1e-10, MIN_FREQUENCY / 2])
def test_frequencies_whose_period_overflows_a_stamp_are_refused(freq):
    """Regression (issue 13): 1e-308 Hz was accepted, then ended the driver with OverflowError."""
    with pytest.raises(ParameterError, match='frequency'):
        check_value('frequency', freq)


def test_edge_past_the_largest_ros_time_is_an_error_not_a_wrap():
    with pytest.raises(ParameterError, match='largest ROS time'):
        edge_ns(MAX_STAMP_NS - NS, 2, 1.0, 0.5, falling=False)
