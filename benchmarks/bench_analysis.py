"""Benchmarks of ``capsule-ros analyze`` (reading + analysis) and of the replay's publishing rate.

Run: ``.venv/bin/python benchmarks/bench_analysis.py [--seconds S]`` (from the repo root).
Prints: the generated recording (messages, size), the wall time of load_recording and of the
analysis, and the messages per second the replay node reaches at a very high rate factor
(no subscriber: the cost of reading + publishing) in its own ROS domain (loopback;
``CAPSULE_TEST_DOMAIN_ID`` or ``ROS_DOMAIN_ID`` when set, else 10-39 from the pid).
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / 'test'))


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument('--seconds', type=float, default=30.0, help='simulated seconds at 1 kHz')
    args = ap.parse_args()
    import test_bag_analysis as tb

    from capsule_ros.analysis.recording import analyze_recording, load_recording, params_for

    with tempfile.TemporaryDirectory() as d:
        bag = Path(d) / 'bench.mcap'
        t0 = time.perf_counter()
        tb.write_recording(bag, duration=args.seconds)
        t_write = time.perf_counter() - t0
        t0 = time.perf_counter()
        rec = load_recording(bag)
        t_load = time.perf_counter() - t0
        n = sum(rec.counts.values())
        t0 = time.perf_counter()
        params, _ = params_for(rec, None)
        s = analyze_recording(rec, params)
        t_an = time.perf_counter() - t0
        print(f'recording: {args.seconds:g} s simulated, {n} messages '
              f'({rec.t.size} capsule/state), {bag.stat().st_size / 1e6:.2f} MB; written in {t_write:.2f} s')
        print(f'load_recording: {t_load:.2f} s = {n / t_load:.0f} msg/s '
              f'({rec.t.size / t_load:.0f} capsule/state per s)')
        print(f'analyze_series: {t_an * 1e3:.1f} ms ({s.motion.label if s.motion else "n/a"})')

        env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
                   ROS_DOMAIN_ID=(os.environ.get('CAPSULE_TEST_DOMAIN_ID')
                                  or os.environ.get('ROS_DOMAIN_ID') or str(10 + os.getpid() % 30)),
                   PYTHONPATH=os.pathsep.join([str(REPO), os.environ.get('PYTHONPATH', '')]))
        t0 = time.perf_counter()
        out = subprocess.run([sys.executable, '-m', 'capsule_ros.nodes.replay', '--ros-args',
                              '-p', f'bag:={bag}', '-p', 'rate:=1000.0'],
                             env=env, capture_output=True, text=True, timeout=600)
        wall = time.perf_counter() - t0
        line = [x for x in out.stderr.splitlines() + out.stdout.splitlines() if 'done' in x]
        print(f'replay at rate 1000 (no subscriber): exit {out.returncode}, {wall:.2f} s wall '
              f'including start-up, {n / wall:.0f} msg/s overall; {line[-1] if line else out.stderr[-300:]}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
