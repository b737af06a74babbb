"""Benchmarks of the simulator and coil driver nodes (real processes, own ROS domain).

    .venv/bin/python benchmarks/bench_nodes.py [--quick]

1. real-time factor as fast as possible, all topics at 1 kHz, simulator + coil driver;
2. the same with the recorder (all topics) and back-pressure, checking nothing was lost;
3. timing in real-time mode (real_time_factor 1): factor and jitter of /clock as a client
   receives it, next to the jitter of a plain Python sleep loop on the same machine;
4. start-up time: process start to the first /clock received by a client (cached map).
"""
from __future__ import annotations

import argparse
import os
import platform
import re
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
CONFIG = REPO / 'config' / 'default.yaml'
DOMAIN = 70 + (os.getpid() + 15) % 30
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ['ROS_DOMAIN_ID'] = str(DOMAIN)
os.environ.setdefault('AMENT_PREFIX_PATH', sys.prefix)
ENV = dict(os.environ, PYTHONPATH=str(REPO), PYTHONUNBUFFERED='1')
LATENESS = re.compile(r'lateness .*? ms, p99 .*? ms, max .*? ms')
STATS = re.compile(r'published (\d+) ticks, t = ([\d.]+) s in ([\d.]+) s wall \(mean real-time factor ([\d.]+)\)'
                   r'.*handshake waits: (\d+), real-time overruns: (\d+)')


def node(name: str, params: dict[str, object], log: Path) -> subprocess.Popen:
    node_name = {'simulator': 'capsule_simulator', 'coil_driver': 'coil_driver', 'recorder': 'capsule_recorder'}[name]
    args = []
    for k, v in params.items():
        text = ('true' if v else 'false') if isinstance(v, bool) else repr(v) if isinstance(v, float) else str(v)
        args += ['-p', f'{node_name}:{k}:={text}']
    return subprocess.Popen([sys.executable, '-m', f'capsule_ros.nodes.{name}', '--ros-args', '--params-file',
                             str(CONFIG), *args], env=ENV, cwd=str(REPO), stdout=open(log, 'wb'),
                            stderr=subprocess.STDOUT, start_new_session=True)


def stop(p: subprocess.Popen) -> None:
    if p.poll() is None:
        p.send_signal(signal.SIGINT)
        try:
            p.wait(10)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


def sim_stats(log: Path) -> dict[str, float]:
    m = STATS.search(log.read_text())
    if not m:
        raise RuntimeError(f'no statistics line in {log}:\n{log.read_text()[-2000:]}')
    n, t, wall, rtf, waits, over = m.groups()
    return {'ticks': int(n), 'sim_time': float(t), 'wall': float(wall), 'rtf': float(rtf),
            'handshake_waits': int(waits), 'overruns': int(over)}


def bench_fast(tmp: Path, sim_seconds: float) -> dict[str, float]:
    log = tmp / 'fast_sim.log'
    sim = node('simulator', {'real_time_factor': 0.0, 'end_time': sim_seconds}, log)
    drv = node('coil_driver', {'amplitude': 0.025}, tmp / 'fast_drv.log')
    try:
        sim.wait(timeout=600)
    finally:
        stop(drv)
        stop(sim)
    return sim_stats(log)


def bench_recorder(tmp: Path, sim_seconds: float) -> dict[str, object]:
    from capsule_ros.bag import summary
    bag = tmp / 'rec.mcap'
    cmd = [sys.executable, '-m', 'capsule_ros.launcher', '--amplitude', '0.025', '--rtf', '0', '--duration',
           str(sim_seconds), '--record', str(bag), '--log-dir', str(tmp / 'rec_logs'), '--domain-id', str(DOMAIN),
           '--timeout', '900', '--config', str(CONFIG)]
    subprocess.run(cmd, env=ENV, cwd=str(REPO), check=True, capture_output=True, timeout=1000)
    stats = sim_stats(tmp / 'rec_logs' / 'simulator.log')
    s = summary(bag)
    counts = {name: t.message_count for name, t in s.topics.items()}
    stats['recorded'] = counts
    stats['lost_state'] = stats['ticks'] - counts.get('/capsule/state', 0)
    return stats


class ClockListener:
    """A client: /clock with the default QoS, receive times from perf_counter."""

    def __init__(self, rt_priority: int = 0) -> None:
        import rclpy
        self.rt_priority = rt_priority
        from rclpy.executors import SingleThreadedExecutor
        from rosgraph_msgs.msg import Clock
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx, domain_id=DOMAIN)
        self.node = rclpy.create_node('bench_clock', context=self.ctx)
        self.recv: list[tuple[float, int]] = []
        self.node.create_subscription(Clock, '/clock', self._cb, 10)
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.node)
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _cb(self, m) -> None:
        self.recv.append((time.perf_counter(), m.clock.sec * 1_000_000_000 + m.clock.nanosec))

    def _spin(self) -> None:
        if self.rt_priority:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(self.rt_priority))
        try:
            self.ex.spin()
        except Exception:  # noqa: BLE001
            pass

    def close(self) -> None:
        import rclpy
        self.ex.shutdown(timeout_sec=2)
        self.node.destroy_node()
        rclpy.shutdown(context=self.ctx)
        self.thread.join(3)


def sleep_loop_jitter(seconds: float = 5.0) -> dict[str, float]:
    """Lateness of a plain absolute-deadline sleep loop at 1 kHz: the machine's own jitter."""
    t0 = time.perf_counter()
    late = []
    dl = t0
    while time.perf_counter() - t0 < seconds:
        dl += 0.001
        d = dl - time.perf_counter()
        if d > 0:
            time.sleep(d)
        late.append(time.perf_counter() - dl)
    a = np.array(late) * 1e3
    return {'p50_ms': float(np.percentile(a, 50)), 'p99_ms': float(np.percentile(a, 99)), 'max_ms': float(a.max())}


def bench_realtime(tmp: Path, wall_seconds: float, prio: int = 0) -> dict[str, float]:
    lis = ClockListener(prio)
    sim = node('simulator', {'real_time_factor': 1.0, 'realtime_priority': prio}, tmp / 'rt_sim.log')
    drv = node('coil_driver', {'amplitude': 0.025}, tmp / 'rt_drv.log')
    try:
        t0 = time.monotonic()
        while not lis.recv and time.monotonic() - t0 < 60:
            time.sleep(0.01)
        time.sleep(1.0 + wall_seconds)
    finally:
        stop(drv)
        stop(sim)
        lis.close()
    a = np.array(lis.recv, dtype=np.float64)
    a = a[a[:, 1] >= 1e9]                       # skip the first second (start-up transients)
    w, s = a[:, 0], a[:, 1] * 1e-9
    factor = (s[-1] - s[0]) / (w[-1] - w[0])
    ideal = w[0] + (s - s[0])                   # where each tick belongs at exactly 1.0
    err = (w - ideal)
    err -= np.median(err)                       # constant transport latency does not count
    ab = np.abs(err) * 1e3
    out = {'factor': float(factor), 'ticks_received': int(len(a)),
           'jitter_p50_ms': float(np.percentile(ab, 50)), 'jitter_p99_ms': float(np.percentile(ab, 99)),
           'jitter_max_ms': float(ab.max())}
    out.update({f'sim_{k}': v for k, v in sim_stats(tmp / 'rt_sim.log').items()})
    m = LATENESS.search((tmp / 'rt_sim.log').read_text())
    out['sim_lateness'] = m.group(0) if m else 'n/a'
    return out


def bench_startup(tmp: Path, repeats: int) -> list[float]:
    """One long-lived client; each repeat starts a fresh simulator + coil driver."""
    times = []
    lis = ClockListener()
    time.sleep(1.0)
    try:
        for k in range(repeats):
            lis.recv.clear()
            t0 = time.perf_counter()
            sim = node('simulator', {'real_time_factor': 1.0}, tmp / f'st_sim{k}.log')
            drv = node('coil_driver', {'amplitude': 0.025}, tmp / f'st_drv{k}.log')
            try:
                while not lis.recv and time.perf_counter() - t0 < 60:
                    time.sleep(0.001)
                times.append(lis.recv[0][0] - t0 if lis.recv else float('nan'))
            finally:
                stop(drv)
                stop(sim)
            time.sleep(1.0)
    finally:
        lis.close()
    return times


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--quick', action='store_true', help='shorter runs')
    opts = ap.parse_args()
    q = opts.quick
    with tempfile.TemporaryDirectory(prefix='bench_nodes_') as td:
        tmp = Path(td)
        print(f'machine: {platform.platform()}, {os.cpu_count()} CPUs, Python {platform.python_version()}, '
              f'load average {os.getloadavg()[0]:.2f}; ROS_DOMAIN_ID={DOMAIN}', flush=True)
        fast = bench_fast(tmp, 10.0 if q else 30.0)
        print(f'[fast] simulator + coil driver, 1 kHz, all topics: {fast["sim_time"]:.1f} s sim in '
              f'{fast["wall"]:.2f} s wall -> real-time factor {fast["rtf"]:.2f} (goal >= 5); '
              f'handshake waits {fast["handshake_waits"]}', flush=True)
        rec = bench_recorder(tmp, 3.0 if q else 10.0)
        print(f'[fast+recorder] back-pressure on: {rec["sim_time"]:.1f} s sim in {rec["wall"]:.2f} s wall -> '
              f'real-time factor {rec["rtf"]:.2f}; ticks published {rec["ticks"]}, state messages lost '
              f'{rec["lost_state"]}; recorded per topic {rec["recorded"]}', flush=True)
        base = sleep_loop_jitter(3.0 if q else 5.0)
        print(f'[baseline] plain Python 1 kHz sleep loop lateness: p50 {base["p50_ms"]:.3f} ms, p99 '
              f'{base["p99_ms"]:.3f} ms, max {base["max_ms"]:.3f} ms (load {os.getloadavg()[0]:.2f})', flush=True)
        for prio in (0, 50):
            rt = bench_realtime(tmp, 5.0 if q else 20.0, prio)
            how = 'normal scheduling' if not prio else f'realtime_priority {prio} (client thread SCHED_FIFO too)'
            print(f'[real-time, {how}] factor {rt["factor"]:.4f} (goal 1.00 +- 0.01) over {rt["ticks_received"]} '
                  f'ticks; /clock jitter at a client: p50 {rt["jitter_p50_ms"]:.3f} ms, p99 '
                  f'{rt["jitter_p99_ms"]:.3f} ms (goal <= 1 ms), max {rt["jitter_max_ms"]:.3f} ms; simulator '
                  f'overruns {rt["sim_overruns"]}; inside the simulator: tick {rt["sim_lateness"]}', flush=True)
        st = bench_startup(tmp, 2 if q else 5)
        print(f'[start-up] process start to first /clock at a running client (cached map; the first repeat includes '
              f'the client\'s first discovery): '
              f'{", ".join(f"{x:.2f}" for x in st)} s; median {np.median(st):.2f} s (goal <= 2 s)', flush=True)
        print(f'load average at the end: {os.getloadavg()[0]:.2f}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
