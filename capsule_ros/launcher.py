"""Start simulator, coil driver and (optionally) recorder together, without ``ros2 launch``.

Used by ``capsule-ros run`` and ``python -m capsule_ros.launcher``.  Every
child runs with ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` and one
``ROS_DOMAIN_ID`` (the environment's, else a free-looking one, printed).
Parameters: the params file (default: the installed ``config/default.yaml``)
plus a generated overrides file with node-specific sections (a plain
``-p`` would lose against the node's section of the params file).

With ``--duration`` the simulator stops at that sim time (``end_time``) and
exits once the recorder has everything; the launcher then stops the coil
driver and the recorder (SIGINT, so the MCAP file is closed properly) and,
with ``--summary``, prints what happened, read back from the recording.
"""
from __future__ import annotations

import argparse
import os
import signal
import sys
import time
from pathlib import Path
from typing import Any, Sequence

from .cli.options import finite, nonneg
from .launch_args import LaunchArgumentError, write_overrides
from .processes import NodeProcess, child_env, node_command, pick_domain_id
from .sim.contract import SIMULATOR_NODE

__all__ = ['add_arguments', 'run', 'main', 'summarize']

#: simulator parameters besides the physical ones (``--set`` accepts these too)
SIMULATOR_SETTINGS = {'contact_model', 'initial_position', 'publish_rate', 'real_time_factor', 'coil_sync',
                      'recorder_lead', 'backpressure', 'history_depth', 'wait_for_recorder', 'end_time',
                      'realtime_priority', 'marker_rate', 'marker_force_scale'}


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Options of ``capsule-ros run``."""
    p.add_argument('--config', metavar='FILE', help='ROS 2 parameters file (default: installed config/default.yaml)')
    p.add_argument('--set', metavar='NAME=VALUE', action='append', default=[],
                   help='simulator parameter override, e.g. --set folds.height=[0.0033] (repeatable)')
    p.add_argument('--amplitude', type=nonneg, help='coil driver P_d [N]')
    p.add_argument('--frequency', type=finite, help='coil driver frequency [Hz]')
    p.add_argument('--duty-cycle', type=finite, help='coil driver duty cycle D')
    p.add_argument('--real-time-factor', '--rtf', type=nonneg, dest='rtf',
                   help='simulator real_time_factor (0 = as fast as possible)')
    p.add_argument('--publish-rate', type=finite, help='simulator publish_rate [Hz]')
    p.add_argument('--duration', type=nonneg, default=0.0,
                   help='stop after this much sim time [s] (0 = until Ctrl-C)')
    p.add_argument('--record', metavar='FILE.mcap', help='record to this MCAP file (default: no recording)')
    p.add_argument('--topics', nargs='*', default=None, help='topics to record (default: all)')
    p.add_argument('--no-sync', action='store_true', help='simulator coil_sync false (plain force input)')
    p.add_argument('--domain-id', type=int, help='ROS_DOMAIN_ID (default: $ROS_DOMAIN_ID, else a free one)')
    p.add_argument('--log-dir', metavar='DIR', help='write each node\'s output to DIR/<node>.log '
                   '(default: the nodes print to this terminal)')
    p.add_argument('--summary', action='store_true', help='print a summary of the recording at the end')
    p.add_argument('--timeout', type=nonneg, default=0.0,
                   help='wall-clock limit [s]; 0 = none (stops everything, exit code 3)')


def _default_config() -> Path:
    from .config import default_config_path
    return default_config_path()


def _overrides(args: argparse.Namespace) -> dict[str, dict[str, Any]]:
    """The options as node-specific overrides: the launch file's mapping, plus ``--set``."""
    from .config import parse_overrides
    from .launch_args import node_overrides
    from .model.params import FOLD_KEYS, PARAMETER_SPECS, ParameterError
    values = {'amplitude': args.amplitude, 'frequency': args.frequency, 'duty_cycle': args.duty_cycle,
              'real_time_factor': args.rtf, 'publish_rate': args.publish_rate,
              'end_time': args.duration or None, 'coil_sync': False if args.no_sync else None,
              'record': bool(args.record),
              'output': str(Path(args.record).resolve()) if args.record else None,
              'topics': ','.join(args.topics) if args.record and args.topics else None}
    out = node_overrides({k: '' if v is None else str(v).lower() if isinstance(v, bool) else repr(v)
                          if isinstance(v, float) else str(v) for k, v in values.items()})
    known = {s.name for s in PARAMETER_SPECS} | set(FOLD_KEYS) | SIMULATOR_SETTINGS
    sim = out.setdefault(SIMULATOR_NODE, {})
    for name, value in parse_overrides(args.set).items():
        if name not in known:
            raise ParameterError(f'--set {name}: not a simulator parameter (known: {", ".join(sorted(known))})')
        sim[name] = [float(v) for v in value] if isinstance(value, list) else (
            float(value) if isinstance(value, int) and not isinstance(value, bool) else value)
    return out


def run(args: argparse.Namespace) -> int:
    """Start the nodes; returns 0 on a clean run (2: bad options, 3: timeout, else a child's code)."""
    from .model.params import ParameterError
    try:
        config = Path(args.config).resolve() if args.config else _default_config()
        if not config.is_file():
            raise ParameterError(f'parameters file {config} does not exist')
        overrides = _overrides(args)
    except (ParameterError, LaunchArgumentError, FileNotFoundError) as exc:
        print(f'capsule-ros run: {exc}', file=sys.stderr)
        return 2
    domain = args.domain_id if args.domain_id is not None else (
        int(os.environ['ROS_DOMAIN_ID']) if os.environ.get('ROS_DOMAIN_ID', '').isdigit() else pick_domain_id())
    env = child_env(domain)
    log_dir = Path(args.log_dir) if args.log_dir else None
    if log_dir:
        log_dir.mkdir(parents=True, exist_ok=True)
    if args.record:
        Path(args.record).resolve().parent.mkdir(parents=True, exist_ok=True)
    print(f'[launcher] ROS_DOMAIN_ID={domain} (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST), params {config}',
          flush=True)
    override_file = str(write_overrides(overrides))
    names = (['recorder'] if args.record else []) + ['simulator', 'coil_driver']
    children: list[NodeProcess] = []
    t_start = time.monotonic()
    code = 0
    interrupted = False

    def _sigint(signum, frame):  # noqa: ARG001
        nonlocal interrupted
        interrupted = True

    old = signal.signal(signal.SIGINT, _sigint)
    old_term = signal.signal(signal.SIGTERM, _sigint)
    try:
        for name in names:
            cmd = node_command(name, ['--ros-args', '--params-file', str(config),
                                      '--params-file', override_file])
            children.append(NodeProcess(name, cmd, log_dir, env, log_name=f'{name}.log'))
        sim = next(c for c in children if c.name == 'simulator')
        while not interrupted:
            if sim.proc.poll() is not None:
                break
            dead = [c for c in children if c.proc.poll() is not None]
            if dead:
                print(f'[launcher] {dead[0].name} exited with code {dead[0].proc.returncode}', file=sys.stderr)
                code = dead[0].proc.returncode or 1
                break
            if args.timeout and time.monotonic() - t_start > args.timeout:
                print(f'[launcher] timeout after {args.timeout:g} s: stopping', file=sys.stderr)
                code = 3
                break
            time.sleep(0.05)
        if sim.proc.poll() is not None and code == 0:
            code = sim.proc.returncode
            if code:
                print(f'[launcher] simulator exited with code {code}', file=sys.stderr)
    finally:
        order = sorted(children, key=lambda c: {'coil_driver': 0, 'simulator': 1, 'recorder': 2}[c.name])
        for c in order:
            rc = c.stop()
            if rc not in (0, -signal.SIGINT, 130) and code == 0 and not interrupted:
                print(f'[launcher] {c.name} stopped with code {rc}', file=sys.stderr)
        signal.signal(signal.SIGINT, old)
        signal.signal(signal.SIGTERM, old_term)
        os.unlink(override_file)
    wall = time.monotonic() - t_start
    print(f'[launcher] done in {wall:.1f} s wall, exit code {code}', flush=True)
    if args.summary and args.record and code == 0:
        try:
            print(summarize(args.record, config, args.set))
        except Exception as exc:  # noqa: BLE001 - a summary problem must say why
            print(f'[launcher] cannot summarize {args.record}: {exc}', file=sys.stderr)
            return 1
    return code


def summarize(path: str | os.PathLike, config: str | os.PathLike | None = None,
              overrides: Sequence[str] = ()) -> str:
    """The ``capsule-ros analyze`` report of the recording, with the messages per topic."""
    from .analysis.report import recording_report
    return recording_report(path, config, overrides)


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog='python -m capsule_ros.launcher', description=__doc__.split('\n')[0])
    add_arguments(p)
    return run(p.parse_args(argv))


if __name__ == '__main__':
    sys.exit(main())
