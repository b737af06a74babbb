"""The DDS settings every capsule_ros participant shares: node processes, the test probe, the
demo's watcher and the live Foxglove bridge.

ROS-free: no rclpy here, only what a process sets before its first DDS participant exists.
"""
from __future__ import annotations

import contextlib
import os
import tempfile
from typing import Iterator

__all__ = ['FASTDDS_PROFILE', 'PROFILE_VARS', 'fastdds_profile', 'clean_stale_shm']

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


def clean_stale_shm(directory: str = '/dev/shm', min_age: float = 30.0) -> list[str]:
    """Remove Fast DDS shared-memory files no process uses any more; the names removed.

    A participant killed with SIGKILL leaves its shared-memory segment (``fastrtps_<hash>``, and
    its ``_el`` lock) behind, and the port's named semaphore (``sem.fastrtps_port<N>_mutex``),
    possibly held; one killed while creating a segment leaves a 1-byte file, and a new
    participant that opens that port hangs in its constructor (seen here: a simulator that never
    published anything).  eProsima's remedy is ``fastdds shm clean``, which the PyPI wheels lack.
    A file is removed only when no process maps it or holds it open (``/proc/*/maps``,
    ``/proc/*/fd``) and it is older than ``min_age`` seconds (a participant creating one now is
    left alone).
    """
    import time
    try:
        names = [n for n in os.listdir(directory) if n.startswith(('fastrtps_', 'sem.fastrtps_'))]
    except OSError:
        return []
    if not names:
        return []
    used: set[str] = set()
    for pid in (p for p in os.listdir('/proc') if p.isdigit()):
        try:
            with open(f'/proc/{pid}/maps') as fh:
                used.update(line.rsplit('/', 1)[-1].strip() for line in fh if 'fastrtps_' in line)
            for fd in os.listdir(f'/proc/{pid}/fd'):
                target = os.readlink(f'/proc/{pid}/fd/{fd}')
                if 'fastrtps_' in target:
                    used.add(target.rsplit('/', 1)[-1])
        except OSError:
            continue
    removed = []
    now = time.time()
    for name in names:
        path = os.path.join(directory, name)
        try:
            if name in used or now - os.stat(path).st_mtime < min_age:
                continue
            os.unlink(path)
            removed.append(name)
        except OSError:
            continue
    return removed
