"""Benchmark: the Sec. 3.3 analyses (forward continuation in P_d, critical boundary).

Prints:
- Fig. 9: the bifurcation continuation for h = 1.3 mm, P_d from 5 mN in 0.2 mN steps up to
  the crossing (300 periods per value, 280 dropped), in-process with the JIT and the map
  warm (goal <= 2 s), best and median of 3, plus the same as a fresh ``capsule-ros
  bifurcation`` process (imports, numba cache load, map from the disk cache);
- Fig. 8a: the critical boundary for 24 fold heights 1.0 .. 3.3 mm over 2 worker processes
  (goal <= 60 s), with an empty map cache (maps built in the workers), with the maps
  cached, and with the coarse-to-fine search (1 mN coarse steps, 0.2 mN fine steps).

Run: .venv/bin/python benchmarks/bench_sec33.py [--jobs 2] [--quick]
"""
from __future__ import annotations

import argparse
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from capsule_ros.analysis.continuation import ContinuationSettings, continuation, pd_grid  # noqa: E402
from capsule_ros.analysis.tasks import critical_force_tasks, run_sweep  # noqa: E402
from capsule_ros.model.params import CapsuleParams, Fold  # noqa: E402


def machine() -> str:
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path('/proc/cpuinfo').read_text().splitlines():
            if line.startswith('model name'):
                cpu = line.split(':', 1)[1].strip()
                break
    except OSError:
        pass
    return f'{cpu}, {os.cpu_count()} cores, Python {platform.python_version()}'


def fig9(repeats: int = 3) -> None:
    from capsule_ros.mapcache import load_or_build
    p = CapsuleParams(folds=(Fold(12.66e-3, 1.3e-3, 1.665e-3),))
    rmap = load_or_build(p)
    st = ContinuationSettings()
    grid = pd_grid(5e-3, 60e-3, 0.2e-3)
    continuation(p, grid[:2], st, rmap)      # JIT warm
    times, cpus, cont = [], [], None
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        cont = continuation(p, grid, st, rmap)
        times.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
    n = len(cont.steps)
    print(f'Fig. 9 (h = 1.3 mm, {st.frequency:g} Hz, D = {st.duty:g}): {n} values of P_d '
          f'({n * st.n_periods} periods), crossed at {cont.critical * 1e3:.1f} mN after '
          f'{cont.before_crossing.label}; best {min(times):.2f} s, median '
          f'{statistics.median(times):.2f} s wall, best {min(cpus):.2f} s CPU (goal <= 2 s)')
    env = dict(os.environ, MPLBACKEND='Agg', PYTHONPATH=str(ROOT))
    cmd = [sys.executable, '-m', 'capsule_ros.cli']    # this source tree
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        subprocess.run(cmd + ['bifurcation', '--set', 'folds.height=[0.0013]', '--from', '0.005',
                              '--to', '0.06', '--step', '0.0002', '--quiet',
                              '--csv', f'{tmp}/b.csv', '--plot', f'{tmp}/b.png'],
                       check=True, capture_output=True, env=env, cwd=ROOT)
        print(f'  as a fresh `python -m capsule_ros.cli bifurcation ... --csv --plot` process: '
              f'{time.perf_counter() - t0:.2f} s')


def fig8a(jobs: int, heights, label: str, cache: str, coarse: float = 0.0) -> list:
    os.environ['CAPSULE_ROS_CACHE'] = cache
    flat = CapsuleParams().to_flat()
    tasks = critical_force_tasks(flat, 'folds.height', heights, ContinuationSettings(),
                                 5e-3, 100e-3, 0.2e-3, coarse)
    t0 = time.perf_counter()
    with ProcessPoolExecutor(max_workers=jobs) as ex:
        res = run_sweep(tasks, ex)
    wall = time.perf_counter() - t0
    busy = sum(r['wall'] for r in res)
    cpu = sum(r['cpu'] for r in res)
    runs = sum(r['n_runs'] for r in res)
    print(f'Fig. 8a, {len(heights)} heights, {label}: {wall:.1f} s wall on {jobs} processes '
          f'(tasks: {busy:.1f} s wall, {cpu:.1f} s CPU, i.e. {cpu / jobs:.1f} s on {jobs} free '
          f'cores; {runs} values of P_d x 300 periods) (goal <= 60 s)')
    return res


def load() -> str:
    try:
        return 'load average ' + ' '.join(Path('/proc/loadavg').read_text().split()[:3])
    except OSError:
        return 'load average unknown'


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument('--jobs', type=int, default=2)
    ap.add_argument('--quick', action='store_true', help='Fig. 9 only')
    args = ap.parse_args()
    print(f'machine: {machine()}; {load()} at the start')
    with tempfile.TemporaryDirectory() as cold, tempfile.TemporaryDirectory() as warm:
        os.environ['CAPSULE_ROS_CACHE'] = warm
        fig9()
        if args.quick:
            return 0
        heights = [round(1.0e-3 + 0.1e-3 * i, 7) for i in range(24)]
        res = fig8a(args.jobs, heights, 'empty map cache', cold)
        res_w = fig8a(args.jobs, heights, 'maps cached', cold)
        res_c = fig8a(args.jobs, heights, 'maps cached, coarse-to-fine (1 mN / 0.2 mN)', cold,
                      coarse=1e-3)
        print('\n| h [mm] | P_crit [mN] | before crossing | coarse-to-fine P_crit | before |')
        print('|---|---|---|---|---|')
        for h, a, b, c in zip(heights, res, res_w, res_c):
            assert a['critical'] == b['critical'] or a['error'] or b['error']
            print(f"| {h * 1e3:.1f} | {a['critical'] * 1e3:.1f} | {a['label']} | "
                  f"{c['critical'] * 1e3:.1f} | {c['label']} |")
        same = sum(a['critical'] == c['critical'] for a, c in zip(res, res_c))
        print(f'\ncoarse-to-fine gives the same critical force for {same} of {len(heights)} heights')
        print(f'{load()} at the end')
    return 0


if __name__ == '__main__':
    sys.exit(main())
