"""``capsule-ros``: the command line of capsule_ros (no ROS needed except for ``run``)."""
from __future__ import annotations

import argparse
import csv
import math
import sys
from pathlib import Path
from typing import Sequence

import numpy as np

from .argtypes import finite, positive
from .config import load_capsule_params, parse_overrides
from .model.params import Excitation, ParameterError

FORCE_CURVE_HEADER = ('x_c', 'F_x', 'F_y', 'M', 'delta_max', 'gamma')
SIMULATE_COLUMNS = ('t', 'x_c', 'v_c', 'x_m', 'v_m', 'F_e', 'F_i', 'F_x', 'F_f', 'gamma')


# value types of the options (also used by the analysis subcommands as cli._finite, ...)
_finite = finite
_positive = positive


def _add_config(p: argparse.ArgumentParser) -> None:
    p.add_argument('--config', metavar='FILE', help='ROS 2 parameters file (default: config/default.yaml)')
    p.add_argument('--set', metavar='NAME=VALUE', action='append', default=[],
                   help='override a parameter, e.g. --set folds.height=[0.0033] (repeatable)')


def _params(args):
    return load_capsule_params(args.config, parse_overrides(args.set))


def _write_csv(path: str | Path, header: Sequence[str], columns: Sequence[np.ndarray]) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open('w', newline='') as fh:
        w = csv.writer(fh)
        w.writerow(header)
        for row in zip(*columns):
            w.writerow([repr(float(v)) for v in row])
    return path


# ------------------------------------------------------------------ force-curve
def cmd_force_curve(args) -> int:
    from .mapcache import load_or_build
    from .model.resistance import influence_range
    from .analysis.plots import plot_force_curve

    params = _params(args)
    lo, hi = influence_range(params)
    x0 = args.x_from if args.x_from is not None else (lo - 2e-3 if params.folds else -5e-3)
    x1 = args.x_to if args.x_to is not None else (hi + 2e-3 if params.folds else 5e-3)
    if not x1 > x0:
        raise ParameterError(f'--to ({x1}) must be greater than --from ({x0})')
    n = int(math.floor((x1 - x0) / args.step + 1e-9)) + 1
    xs = x0 + args.step * np.arange(n)
    models = ['G', 'T'] if args.model == 'both' else [args.model]
    curves = {}
    for model in models:
        rmap = load_or_build(params, model=model, step=min(args.step, 1e-5))
        cols = {name: rmap.at(xs, name) for name in FORCE_CURVE_HEADER[1:]}
        bad = int(np.sum(np.interp(xs, rmap.x, rmap.residual, left=0, right=0) > 1e-6))
        if bad:
            print(f'warning: {bad} positions did not converge (residual > 1e-6)', file=sys.stderr)
        curves[f'Analytical-{model}'] = {'x_c': xs, **cols}
        print(f'Analytical-{model}: peak resisting force -F_x = {-cols["F_x"].min() * 1e3:.3f} mN '
              f'at x_c = {xs[int(np.argmin(cols["F_x"]))] * 1e3:.3f} mm; pitch range '
              f'[{cols["gamma"].min():.4f}, {cols["gamma"].max():.4f}] rad')
    first = curves[f'Analytical-{models[0]}']
    out = _write_csv(args.csv, FORCE_CURVE_HEADER, [first[k] for k in FORCE_CURVE_HEADER])
    print(f'wrote {out} ({n} rows, model {models[0]})')
    if args.plot:
        print(f'wrote {plot_force_curve(curves, args.plot, params.folds)}')
    return 0


# ------------------------------------------------------------------ simulate
def cmd_simulate(args) -> int:
    from .mapcache import load_or_build
    from .model.dynamics import simulate
    from .analysis.plots import plot_time_series

    params = _params(args)
    exc = Excitation(amplitude=args.amplitude, frequency=args.frequency, duty_cycle=args.duty)
    rmap = load_or_build(params, model=args.model)
    series = simulate(params, rmap, exc, args.duration, x_c0=args.x0, sample_rate=args.rate)
    x = series['x_c']
    crossed = [f for f in params.folds if x[-1] - params.L - params.R > f.x_b + f.w]
    print(f'simulated {args.duration:g} s at P_d = {args.amplitude * 1e3:g} mN, '
          f'{args.frequency:g} Hz, D = {args.duty:g}: x_c {x[0] * 1e3:.3f} -> {x[-1] * 1e3:.3f} mm, '
          f'mean speed {(x[-1] - x[0]) / args.duration * 1e3:.3f} mm/s; '
          f'folds crossed: {len(crossed)} of {len(params.folds)}')
    if args.csv:
        out = _write_csv(args.csv, SIMULATE_COLUMNS, [series[k] for k in SIMULATE_COLUMNS])
        print(f'wrote {out} ({len(x)} rows)')
    if args.plot:
        title = f'P_d = {args.amplitude * 1e3:g} mN, f = {args.frequency:g} Hz, D = {args.duty:g}'
        print(f'wrote {plot_time_series(series, args.plot, title)}')
    return 0


# ------------------------------------------------------------------ parser
def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog='capsule-ros',
        description='Vibro-impact capsule robot crossing intestinal folds (Yan, Guo, Tian, Liu). '
                    'All values SI: m, N, s, rad.')
    sub = parser.add_subparsers(dest='command', required=True, metavar='COMMAND')

    p = sub.add_parser('force-curve', help='resisting force, pitch and penetration against x_c (Figs. 6-7)')
    _add_config(p)
    p.add_argument('--model', choices=['G', 'T', 'both'], default='G',
                   help="'G' with rotation (default), 'T' translation only; 'both' plots both, CSV of G")
    p.add_argument('--from', dest='x_from', type=_finite, metavar='X0', help='first x_c [m]')
    p.add_argument('--to', dest='x_to', type=_finite, metavar='X1', help='last x_c [m]')
    p.add_argument('--step', type=_positive, default=1e-5, metavar='DX', help='x_c step [m] (default 1e-5)')
    p.add_argument('--csv', required=True, metavar='OUT.csv', help='CSV: x_c,F_x,F_y,M,delta_max,gamma')
    p.add_argument('--plot', metavar='OUT.png', help='plot of -F_x and gamma against x_c')
    p.set_defaults(func=cmd_force_curve)

    p = sub.add_parser('simulate', help='time series of the vibro-impact dynamics (eqs. 28-31)')
    _add_config(p)
    p.add_argument('--model', choices=['G', 'T'], default='G', help='contact model of the resistance map')
    p.add_argument('--amplitude', type=_finite, required=True, metavar='N', help='P_d [N]')
    p.add_argument('--frequency', type=_positive, required=True, metavar='HZ', help='1/T [Hz]')
    p.add_argument('--duty', type=_finite, required=True, metavar='D', help='duty cycle, 0 < D < 1')
    p.add_argument('--duration', type=_positive, required=True, metavar='S', help='simulated time [s]')
    p.add_argument('--x0', type=_finite, default=0.0, metavar='X', help='initial x_c [m] (default 0)')
    p.add_argument('--rate', type=_positive, default=1000.0, metavar='HZ', help='samples per second (default 1000)')
    p.add_argument('--csv', metavar='OUT.csv', help='CSV: ' + ','.join(SIMULATE_COLUMNS))
    p.add_argument('--plot', metavar='OUT.png', help='x_c, x_m against time and the phase portrait')
    p.set_defaults(func=cmd_simulate)

    _add_optional_commands(sub)
    return parser


#: modules that add subcommands with ``register(subparsers)``
ANALYSIS_COMMAND_MODULES = ('capsule_ros.analysis.sec33_cli', 'capsule_ros.analysis.bag_cli')


def _add_optional_commands(sub) -> None:
    """Subcommands living in other modules (ROS launcher, analysis), when present."""
    from importlib import import_module
    from importlib.util import find_spec

    if find_spec('capsule_ros.launcher') is not None:
        launcher = import_module('capsule_ros.launcher')
        p = sub.add_parser('run', help='start simulator, coil driver and recorder together '
                                       '(where ros2 launch is not available)')
        launcher.add_arguments(p)
        p.set_defaults(func=launcher.run)
    for name in ANALYSIS_COMMAND_MODULES:
        if find_spec(name) is not None:
            import_module(name).register(sub)


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (ParameterError, ValueError, FileNotFoundError) as exc:
        print(f'capsule-ros {args.command}: error: {exc}', file=sys.stderr)
        return 2


if __name__ == '__main__':
    sys.exit(main())
