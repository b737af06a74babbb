"""Soak: many parameter changes and resets over one long recorded run; memory stays flat and the
recording is complete between resets (issue 13).

    .venv/bin/python benchmarks/soak.py [--changes 10000] [--resets 1000] [--out DIR]

Simulator (real time), coil driver and recorder as real processes on a domain of their own.  A
client in this process sets random in-range values of parameters that keep the map (friction,
damping, the springs' stiffnesses; the coil driver's amplitude, frequency and duty cycle), one at
a time, and every ``changes / resets`` changes calls ``capsule_simulator/reset``.  Printed: the
resident memory (VmRSS) of the three processes at every tenth of the run, and, from the
recording read back, that every epoch between two resets holds every tick from t = 0 on
(``capsule/state`` on the 1 ms grid without a gap, in order).
"""
from __future__ import annotations

import argparse
import os
import random
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from capsule_ros.testing import NodeProcess, Probe, child_env, fresh_domain_id, param_args  # noqa: E402

CONFIG = REPO / 'config' / 'default.yaml'
NS = 1_000_000_000
#: parameter -> (node, lo, hi): none of them enters the resistance map
KNOBS = {
    'tissue.friction': ('capsule_simulator', 0.1, 0.4),
    'spring.damping': ('capsule_simulator', 0.005, 0.03),
    'spring.front_stiffness': ('capsule_simulator', 2e4, 4e4),
    'spring.rear_stiffness': ('capsule_simulator', 4e4, 7e4),
    'amplitude': ('coil_driver', 0.015, 0.03),
    'frequency': ('coil_driver', 10.0, 40.0),
    'duty_cycle': ('coil_driver', 0.2, 0.8),
}


def rss_kb(pid: int) -> int:
    with open(f'/proc/{pid}/status') as fh:
        for line in fh:
            if line.startswith('VmRSS:'):
                return int(line.split()[1])
    return -1


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--changes', type=int, default=10_000)
    ap.add_argument('--resets', type=int, default=1_000)
    ap.add_argument('--out', type=Path, default=None, help='keep the recording and logs here')
    args = ap.parse_args()
    domain = fresh_domain_id()
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    os.environ.setdefault('AMENT_PREFIX_PATH', sys.prefix)
    work = args.out or Path(tempfile.mkdtemp(prefix='capsule_soak_'))
    work.mkdir(parents=True, exist_ok=True)
    bag = work / 'soak.mcap'
    env = child_env(domain, {'PYTHONPATH': str(REPO)})
    rec = NodeProcess.node('recorder', param_args('capsule_recorder', None, {'output': str(bag)}), work, env, cwd=REPO)
    sim = NodeProcess.node('simulator', param_args('capsule_simulator', CONFIG, {
        'real_time_factor': 1.0, 'wait_for_recorder': True}), work, env, cwd=REPO)
    drv = NodeProcess.node('coil_driver', param_args('coil_driver', CONFIG, {'amplitude': 0.025}), work, env, cwd=REPO)
    procs = {'simulator': sim, 'coil_driver': drv, 'recorder': rec}
    probe = Probe('soak', domain)
    rng = random.Random(20261215)
    every = max(1, args.changes // max(args.resets, 1))
    rows = []
    refused = resets = 0
    t0 = time.monotonic()
    try:
        from std_srvs.srv import Trigger
        probe.wait_for_node('capsule_simulator', timeout=120)
        probe.wait_for_node('coil_driver', timeout=120)
        probe.wait_for_node('capsule_recorder', timeout=120)
        for node in ('capsule_simulator', 'coil_driver'):   # the first calls wait for discovery
            probe.get_parameters(node, ['use_sim_time'], timeout=120)
        names = list(KNOBS)
        for k in range(args.changes):
            if k % max(1, args.changes // 10) == 0:
                rows.append((k, resets, time.monotonic() - t0, {n: rss_kb(p.pid) for n, p in procs.items()}))
                print(f'[soak] {k} changes, {resets} resets, {rows[-1][2]:.0f} s: RSS ' +
                      ', '.join(f'{n} {v / 1024:.1f} MiB' for n, v in rows[-1][3].items()), flush=True)
            name = rng.choice(names)
            node, lo, hi = KNOBS[name]
            (res,) = probe.set_parameters(node, {name: rng.uniform(lo, hi)})
            refused += not res.successful
            if (k + 1) % every == 0 and resets < args.resets:
                assert probe.call(Trigger, '/capsule_simulator/reset').success
                resets += 1
            for n, p in procs.items():
                if not p.alive():
                    raise RuntimeError(f'{n} died:\n{p.output()[-3000:]}')
        rows.append((args.changes, resets, time.monotonic() - t0, {n: rss_kb(p.pid) for n, p in procs.items()}))
        print(f'[soak] {args.changes} changes ({refused} refused), {resets} resets in {rows[-1][2]:.0f} s: RSS ' +
              ', '.join(f'{n} {v / 1024:.1f} MiB' for n, v in rows[-1][3].items()), flush=True)
    finally:
        probe.close()
        codes = {n: p.stop() for n, p in reversed(list(procs.items()))}
    print(f'[soak] exit codes {codes}')
    first, last = rows[1][3] if len(rows) > 1 else rows[0][3], rows[-1][3]
    for n in procs:
        print(f'[soak] {n}: RSS {first[n] / 1024:.1f} MiB after the first tenth -> {last[n] / 1024:.1f} MiB at '
              f'the end ({(last[n] - first[n]) / 1024:+.1f} MiB)')
    # the recording: every epoch from t = 0 on the 1 ms grid, no gap
    from capsule_ros.bag import read_messages
    epochs, prev, gaps, states = [], None, 0, 0
    for _, _, m in read_messages(bag, topics=['/capsule/state']):
        t = m.header.stamp.sec * NS + m.header.stamp.nanosec
        states += 1
        if t == 0 or prev is None:        # a new epoch (within one, t = 0 comes once)
            epochs.append([t, t])
            gaps += t != 0
        elif t != prev + 1_000_000:
            gaps += 1
        else:
            epochs[-1][1] = t
        prev = t
    print(f'[soak] recording: {states} capsule/state messages in {len(epochs)} epochs (resets + 1 = {resets + 1}); '
          f'epochs not starting at 0 or with a gap: {gaps}; longest epoch {max(e[1] for e in epochs) / NS:.3f} s')
    return 0 if gaps == 0 and all(c == 0 for c in codes.values()) else 1


if __name__ == '__main__':
    sys.exit(main())
