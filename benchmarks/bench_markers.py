"""Do the markers slow the simulator?  Real-time factor as fast as possible, markers off and on.

    .venv/bin/python benchmarks/bench_markers.py [--sim-seconds 30] [--cycles 4]

Simulator + coil driver as real processes (own ROS domain: $CAPSULE_ROS_DOMAIN_RANGE),
``real_time_factor 0``, ``end_time`` S, the default 25 mN / 20 Hz excitation, all per-tick topics
at 1 kHz.  Each cycle runs three settings one after the other, so that the machine's load drifts
over all alike: ``marker_rate 0`` (off); ``marker_rate 30`` (the default) with nobody
subscribed; ``marker_rate 30`` with a client in this process subscribed to ``capsule/markers``
(raw, counted), so the markers really cross DDS.  Also prints the in-process cost of building
one MarkerArray (template pack).
"""
from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import tempfile
import threading
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from capsule_ros.testing import NodeProcess, child_env, fresh_domain_id, param_args  # noqa: E402

CONFIG = REPO / 'config' / 'default.yaml'
DOMAIN = fresh_domain_id()
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('AMENT_PREFIX_PATH', sys.prefix)


def sim_stats(text: str) -> dict[str, float]:
    from bench_nodes import STATS   # the simulator's statistics line, parsed as bench_nodes does
    m = STATS.search(text)
    if not m:
        raise RuntimeError(f'no statistics line:\n{text[-2000:]}')
    n, t, wall, rtf, _, _ = m.groups()
    return {'ticks': int(n), 'sim_time': float(t), 'wall': float(wall), 'rtf': float(rtf)}


class MarkerCounter:
    """An rclpy client in this process: counts raw capsule/markers messages."""

    def __init__(self) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from visualization_msgs.msg import MarkerArray
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx, domain_id=DOMAIN)
        self.node = rclpy.create_node('bench_markers', context=self.ctx)
        self.count = 0
        self.bytes = 0
        self.node.create_subscription(MarkerArray, 'capsule/markers', self._cb, 100, raw=True)
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.node)
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _cb(self, data: bytes) -> None:
        self.count += 1
        self.bytes += len(data)

    def _spin(self) -> None:
        try:
            self.ex.spin()
        except Exception:  # noqa: BLE001 - shutdown races
            pass

    def close(self) -> None:
        import rclpy
        self.ex.shutdown(timeout_sec=2)
        self.node.destroy_node()
        rclpy.shutdown(context=self.ctx)
        self.thread.join(3)


def run_once(tmp: Path, sim_seconds: float, rate: float, subscribed: bool, k: int) -> dict[str, float]:
    env = child_env(DOMAIN, {'PYTHONPATH': str(REPO)})
    counter = MarkerCounter() if subscribed else None
    sim = NodeProcess.node('simulator', param_args('capsule_simulator', CONFIG, {
        'real_time_factor': 0.0, 'end_time': sim_seconds, 'marker_rate': rate}), tmp / f'run{k}', env, cwd=REPO)
    drv = NodeProcess.node('coil_driver', param_args('coil_driver', CONFIG, {'amplitude': 0.025}),
                           tmp / f'run{k}', env, cwd=REPO)
    try:
        sim.wait(timeout=900)
    finally:
        drv.stop()
        sim.stop()
        if counter is not None:
            time.sleep(0.5)   # the last markers in flight
            counter.close()
    out = sim_stats(sim.output())
    out.update(markers=counter.count if counter else 0,
               marker_kB=counter.bytes / max(counter.count, 1) / 1e3 if counter else 0.0)
    return out


def pack_cost(n: int = 3000) -> float:
    from capsule_ros.model.params import TABLE1
    from capsule_ros.nodes.markers import MarkerTemplate
    from capsule_ros.sim.contract import STATE_NAMES
    tpl = MarkerTemplate(TABLE1)
    row = [0.0] * len(STATE_NAMES)
    for name, v in dict(x_c=0.012, x_m=0.0124, F_e=0.02, F_resist=-0.01, delta_max=6e-5, gamma=0.1).items():
        row[STATE_NAMES.index(name)] = v
    times = []
    for i in range(n):
        t0 = time.perf_counter()
        tpl.pack(i * 1_000_000, row, 0.5)
        times.append(time.perf_counter() - t0)
    return statistics.median(times) * 1e6


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--sim-seconds', type=float, default=30.0)
    ap.add_argument('--cycles', type=int, default=4)
    args = ap.parse_args()
    print(f'machine: {platform.platform()}, {os.cpu_count()} CPUs, Python {platform.python_version()}, '
          f'load average {os.getloadavg()[0]:.2f}; ROS_DOMAIN_ID={DOMAIN}', flush=True)
    us = pack_cost()
    print(f'[in-process] one capsule/markers MarkerArray (geometry + template pack): {us:.1f} us median; '
          f'at 30 Hz that is {30 * us / 1e3:.2f} ms per simulated second', flush=True)
    modes = (('off', 0.0, False), ('on, not subscribed', 30.0, False), ('on, subscribed', 30.0, True))
    runs: dict[str, list[dict[str, float]]] = {m[0]: [] for m in modes}
    with tempfile.TemporaryDirectory(prefix='bench_markers_') as tmp:
        k = 0
        for _ in range(args.cycles):
            for name, rate, subscribed in modes:
                r = run_once(Path(tmp), args.sim_seconds, rate, subscribed, k)
                k += 1
                runs[name].append(r)
                extra = f'; markers received {r["markers"]} ({r["marker_kB"]:.1f} kB each)' if subscribed else ''
                print(f'[run {k}] markers {name}: {r["sim_time"]:.1f} s sim in {r["wall"]:.2f} s wall -> '
                      f'real-time factor {r["rtf"]:.2f}{extra}', flush=True)
    off = [r['rtf'] for r in runs['off']]
    print(f'[result] median real-time factor, markers off: {statistics.median(off):.2f}', flush=True)
    for name, _, _ in modes[1:]:
        on = [r['rtf'] for r in runs[name]]
        print(f'[result] markers {name}: median {statistics.median(on):.2f}, ratio to off '
              f'{statistics.median(on) / statistics.median(off):.3f} (per cycle: '
              + ', '.join(f'{b / a:.3f}' for a, b in zip(off, on)) + ')', flush=True)
    print(f'load average at the end: {os.getloadavg()[0]:.2f}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
