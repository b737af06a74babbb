"""Benchmark: building the resistance map (eqs. 25-27 at every x_c) and its caches.

Prints:
- the time to build the Table 1 map (Analytical-G and -T) at the default 10 um step
  (goal: >= 2000 positions in <= 0.5 s), best of several runs, JIT already warm;
- the JIT compile cost at first use, cold (empty numba cache) and with numba's
  on-disk cache warm, each measured in a fresh process;
- loading the map from the capsule_ros map cache.

Run: .venv/bin/python benchmarks/bench_map.py
"""
from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time

FIRST_USE = r'''
import time
t0 = time.perf_counter()
from capsule_ros.model.contact import ContactModel
from capsule_ros.model.equilibrium import EquilibriumSolver
from capsule_ros.model.params import CapsuleParams
t1 = time.perf_counter()
p = CapsuleParams()
s = EquilibriumSolver(ContactModel(p), p.G)
s.flat(); s.newton(10e-3, 3e-5, 0.01)
t2 = time.perf_counter()
print(f"{t1 - t0:.3f} {t2 - t1:.3f}")
'''


def first_use(env: dict) -> tuple[float, float]:
    out = subprocess.run([sys.executable, '-c', FIRST_USE], env=env, capture_output=True,
                         text=True, check=True)
    imp, jit = out.stdout.split()
    return float(imp), float(jit)


def main() -> None:
    from capsule_ros.mapcache import load_or_build
    from capsule_ros.model.params import CapsuleParams
    from capsule_ros.model.resistance import build_map

    p = CapsuleParams()
    build_map(p, step=1e-4)                      # compile once
    for model in ('G', 'T'):
        times = []
        for _ in range(5):
            t = time.perf_counter()
            m = build_map(p, model=model)
            times.append(time.perf_counter() - t)
        n = len(m.F_x)
        print(f'map build Analytical-{model}: {n} positions, best {min(times):.3f} s, '
              f'median {sorted(times)[2]:.3f} s ({min(times) / n * 1e6:.0f} us/position), '
              f'max residual {m.residual.max():.1e}')

    with tempfile.TemporaryDirectory() as cold:
        env = dict(os.environ, NUMBA_CACHE_DIR=cold)
        imp, jit_cold = first_use(env)
        print(f'first use, empty numba cache: import {imp:.2f} s, JIT compile + first solve {jit_cold:.2f} s')
        imp, jit_warm = first_use(env)
        print(f'first use, numba cache warm:  import {imp:.2f} s, load + first solve {jit_warm:.2f} s')

    with tempfile.TemporaryDirectory() as cache:
        os.environ['CAPSULE_ROS_CACHE'] = cache
        t = time.perf_counter()
        load_or_build(p)
        built = time.perf_counter() - t
        t = time.perf_counter()
        load_or_build(p)
        loaded = time.perf_counter() - t
        print(f'map cache: build + store {built:.3f} s, load {loaded * 1e3:.1f} ms')


if __name__ == '__main__':
    main()
