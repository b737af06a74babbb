"""The DDS settings every capsule_ros participant shares: node processes, the test probe, the
demo's watcher and the live Foxglove bridge.

ROS-free: no rclpy here, only what a process sets before its first DDS participant exists.
"""
from __future__ import annotations

import contextlib
import os
import tempfile
from typing import Iterator

__all__ = ['FASTDDS_PROFILE', 'PROFILE_VARS', 'fastdds_profile']

#: Fast DDS profile of every capsule_ros participant (unless the user gives one with
#: ``FASTRTPS_DEFAULT_PROFILES_FILE``).  Reliable writers send a heartbeat ("what I sent so far")
#: every 50 ms instead of Fast DDS's default 3 s.  A sample that the shared-memory transport
#: dropped (a reader's port full while its process had no CPU) is re-sent only after the reader
#: learns of it from a heartbeat; small messages (/clock, capsule/pitch, the recorder's progress)
#: carry none piggybacked, so with the default such a drop stalled a topic for up to 3 s and with
#: it the recorder's progress and the simulator (benchmarks/RESULTS-nodes.md).  QoS (reliability,
#: durability, history) still comes from ROS, so every default client matches as before.
FASTDDS_PROFILE = '''<?xml version="1.0" encoding="UTF-8" ?>
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <data_writer profile_name="capsule_ros_writer" is_default_profile="true">
    <times>
      <heartbeatPeriod><sec>0</sec><nanosec>50000000</nanosec></heartbeatPeriod>
    </times>
  </data_writer>
</profiles>
'''
#: where Fast DDS looks for a default profile file (either one set = the user's own profile)
PROFILE_VARS = ('FASTRTPS_DEFAULT_PROFILES_FILE', 'FASTDDS_DEFAULT_PROFILES_FILE')
_FAST_DDS = ('rmw_fastrtps_cpp', 'rmw_fastrtps_dynamic_cpp')


@contextlib.contextmanager
def fastdds_profile() -> Iterator[str | None]:
    """Name :data:`FASTDDS_PROFILE` in the environment while the block makes the process's first
    DDS participant (Fast DDS reads the file then, once per process); yields its path, or None
    when another RMW is used or the user set a profile of their own (theirs wins)."""
    if any(os.environ.get(k) for k in PROFILE_VARS) or \
            os.environ.get('RMW_IMPLEMENTATION', _FAST_DDS[0]) not in _FAST_DDS:
        yield None
        return
    fd, path = tempfile.mkstemp(prefix='capsule_ros_fastdds_', suffix='.xml')
    with os.fdopen(fd, 'w') as f:
        f.write(FASTDDS_PROFILE)
    os.environ[PROFILE_VARS[0]] = path
    try:
        yield path
    finally:
        os.environ.pop(PROFILE_VARS[0], None)
        with contextlib.suppress(OSError):
            os.unlink(path)
