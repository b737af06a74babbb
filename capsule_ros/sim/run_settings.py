"""The simulator's run settings that are not physics: their ranges, in one table.

The node declares its parameters with these ranges and the launch arguments check their values
against the same table (:mod:`capsule_ros.launch_args`), so a value refused at ``ros2 launch``
time is exactly one the node would refuse.
"""
from __future__ import annotations

__all__ = ['MIN_RATE', 'MAX_RATE', 'MIN_RTF', 'RANGES']

#: slowest tick rate [Hz]: a period must stay far inside the integer-nanosecond clock
#: (1e-308 Hz overflowed)
MIN_RATE = 1.0
MAX_RATE = 100_000.0
#: smallest non-zero real-time factor: the wall deadlines must stay representable (1e-308 overflowed)
MIN_RTF = 1e-3
#: name -> (lo, hi): the declared range of each run setting
RANGES = {
    'publish_rate': (MIN_RATE, MAX_RATE),        # ticks per second of simulation time [Hz]
    'real_time_factor': (0.0, 1e6),              # 0 (as fast as possible) or >= MIN_RTF
    'end_time': (0.0, 1e9),                      # [s], 0: run forever
    'initial_position': (-10.0, 10.0),           # x_c at t = 0 [m]
}
