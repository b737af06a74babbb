"""``capsule-ros bifurcation`` and ``capsule-ros critical-force`` (Sec. 3.3, Figs. 8-13)."""
from __future__ import annotations

import argparse
import csv
import math
import os
import sys
import time
from pathlib import Path

from ..model.params import ParameterError
from .common import add_config, params_from_args
from .options import finite, positive

__all__ = ['register', 'cmd_bifurcation', 'cmd_critical_force']

BIFURCATION_HEADER = ('P_d', 'label', 'period', 'front', 'rear', 'crossed', 'k', 't', 'x_r',
                      'v_r', 'x_c', 'v_c')
CRITICAL_HEADER = ('value', 'critical_P_d', 'crossed', 'label_before', 'family', 'P_d_before',
                   'n_runs', 'wall_s', 'error')
#: the parameters of Figs. 8a, 11a, 12a, 13a first; any other scalar model parameter works too
VARY_NAMES = ('folds.height', 'folds.half_width', 'tissue.thickness', 'tissue.young_modulus',
              'folds.position')


def _vary_names() -> tuple[str, ...]:
    from ..model.params import PARAMETER_SPECS
    return VARY_NAMES + tuple(s.name for s in PARAMETER_SPECS if s.name not in VARY_NAMES)


def _add_excitation(p: argparse.ArgumentParser) -> None:
    from ..analysis.sweep import CALIBRATED_DUTY, CALIBRATED_FREQUENCY
    p.add_argument('--frequency', type=positive, default=CALIBRATED_FREQUENCY, metavar='HZ',
                   help=f'excitation frequency 1/T [Hz] (default {CALIBRATED_FREQUENCY:g}, calibrated, '
                        'docs/sec33.md)')
    p.add_argument('--duty', type=finite, default=CALIBRATED_DUTY, metavar='D',
                   help=f'duty cycle D of eq. (28), 0 < D < 1 (default {CALIBRATED_DUTY:g}, calibrated)')
    p.add_argument('--periods', type=int, default=300, metavar='N',
                   help='excitation periods per value of P_d (default 300)')
    p.add_argument('--record', type=int, default=20, metavar='N',
                   help='last periods recorded and classified (default 20: 280 dropped)')
    p.add_argument('--x0', type=finite, default=0.0, metavar='X',
                   help='initial head-centre position x_c [m] (default 0)')
    p.add_argument('--rtol', type=positive, default=1e-6, help='integrator rtol (default 1e-6)')
    p.add_argument('--atol', type=positive, default=1e-9, help='integrator atol (default 1e-9)')


def _settings(args):
    from ..analysis.sweep import ContinuationSettings
    return ContinuationSettings(frequency=args.frequency, duty=args.duty, n_periods=args.periods,
                                n_record=args.record, x0=args.x0, rtol=args.rtol,
                                atol=args.atol)


def cmd_bifurcation(args) -> int:
    from ..mapcache import load_or_build
    from ..analysis.classify import paper_label
    from ..analysis.sec33_plots import plot_bifurcation
    from ..analysis.sweep import continuation, crossed_position, pd_grid, studied_fold

    params = params_from_args(args)
    settings = _settings(args)
    grid = pd_grid(args.pd_from, args.pd_to, args.pd_step)
    fold = studied_fold(params, settings.x0)
    rmap = load_or_build(params, model='G')
    print(f'fold x_b = {fold.x_b * 1e3:g} mm, h = {fold.h * 1e3:g} mm, w = {fold.w * 1e3:g} mm: '
          f'crossed when x_c > {crossed_position(params, fold) * 1e3:.3f} mm; '
          f'{grid.size} values of P_d, {settings.frequency:g} Hz, D = {settings.duty:g}',
          file=sys.stderr)
    t0 = time.perf_counter()
    last = ['']

    def on_step(s):
        if args.quiet:
            return
        if s.label != last[0] or s.crossed:
            print(f'  P_d = {s.P_d * 1e3:7.2f} mN: {s.label}', file=sys.stderr)
        last[0] = s.label

    cont = continuation(params, grid, settings, rmap, on_step=on_step)
    wall = time.perf_counter() - t0
    if cont.critical is not None:
        before = cont.before_crossing
        print(f'crossed at P_d = {cont.critical * 1e3:.4g} mN; last motion before crossing: '
              f'{before.label if before else "none"} ({wall:.2f} s)')
    else:
        print(f'not crossed up to P_d = {grid[-1] * 1e3:.4g} mN ({wall:.2f} s)')
    if args.csv:
        path = Path(args.csv)
        path.parent.mkdir(parents=True, exist_ok=True)
        with path.open('w', newline='') as fh:
            w = csv.writer(fh)
            w.writerow(BIFURCATION_HEADER)
            for s in cont.steps:
                lab = paper_label(s.label) if args.paper_labels else s.label
                head = [repr(s.P_d), lab, s.period or 0, s.front, s.rear, int(s.crossed)]
                if s.crossed:
                    w.writerow(head + [-1, 'nan', 'nan', 'nan', repr(s.x_c), 'nan'])
                for k, row in enumerate(s.section):
                    w.writerow(head + [k] + [repr(float(v)) for v in row])
        print(f'wrote {path}')
    if args.portrait:
        from ..analysis.sec33_plots import plot_portraits
        from ..analysis.sweep import steady_series
        ok = [s for s in cont.steps if not s.crossed]
        if not ok:
            raise ParameterError('--portrait: no steady motion before the crossing')
        items = []
        for pd in args.portrait:
            s = min(ok, key=lambda st: abs(st.P_d - pd))
            lab = paper_label(s.label) if args.paper_labels else s.label
            items.append((f'P_d = {s.P_d * 1e3:.4g} mN: {lab}',
                          steady_series(params, s, settings, rmap=rmap)))
        out = args.portrait_plot or (str(Path(args.plot).with_suffix('')) + '-portraits.png'
                                     if args.plot else 'portraits.png')
        print(f'wrote {plot_portraits(items, out)}')
    if args.crossing_plot:
        from ..analysis.sec33_plots import plot_crossing
        from ..analysis.sweep import crossing_series, steady_series
        before = cont.before_crossing
        if cont.critical is None or before is None:
            raise ParameterError('--crossing-plot: no crossing after a steady motion in the range')
        lab = paper_label(before.label) if args.paper_labels else before.label
        under = steady_series(params, before, settings, n_periods=20, samples_per_period=40,
                              rmap=rmap)
        over = crossing_series(params, before, cont.critical, settings, rmap=rmap)
        out = plot_crossing((f'under: P_d = {before.P_d * 1e3:.4g} mN ({lab}), steady', under),
                            (f'over: P_d = {cont.critical * 1e3:.4g} mN, crossing', over),
                            crossed_position(params, fold), args.crossing_plot)
        print(f'wrote {out}')
    if args.plot:
        fold_txt = f'h = {fold.h * 1e3:g} mm, w = {fold.w * 1e3:g} mm'
        title = (f'{fold_txt}, E = {params.E * 1e-3:g} kPa, H = {params.H * 1e3:g} mm; '
                 f'{settings.frequency:g} Hz, D = {settings.duty:g}')
        print(f'wrote {plot_bifurcation(cont, args.plot, title, paper_names=args.paper_labels)}')
    return 0


def cmd_critical_force(args) -> int:
    from concurrent.futures import ProcessPoolExecutor
    from ..analysis.classify import family_of_label, paper_label
    from ..analysis.sec33_plots import plot_critical_force
    from ..analysis.sweep import critical_force_tasks, pd_grid, run_sweep

    name, lo, hi, step = args.vary
    try:
        lo, hi, step = float(lo), float(hi), float(step)
    except ValueError:
        raise ParameterError(f'--vary {name}: FROM TO STEP must be numbers, got {args.vary[1:]}') from None
    if name not in _vary_names():
        raise ParameterError(f'--vary: {name!r} is not one of {", ".join(_vary_names())}')
    values = pd_grid(lo, hi, step)
    params = params_from_args(args)
    flat = params.to_flat()
    settings = _settings(args)
    from ..analysis.sweep import vary_params
    from ..model.params import CapsuleParams
    for v in (values[0], values[-1]):    # refuse a bad range before starting workers
        CapsuleParams.from_flat(vary_params(flat, name, v), strict=True)
    tasks = critical_force_tasks(flat, name, values, settings, args.pd_from, args.pd_to,
                                 args.pd_step, args.coarse_step)
    jobs = args.jobs if args.jobs else (os.cpu_count() or 1)
    t0 = time.perf_counter()
    print(f'{len(tasks)} values of {name}, P_d {args.pd_from * 1e3:g}..{args.pd_to * 1e3:g} mN '
          f'step {args.pd_step * 1e3:g} mN'
          + (f' (coarse {args.coarse_step * 1e3:g} mN)' if args.coarse_step else '')
          + f', {jobs} process(es)', file=sys.stderr)

    def progress(done, total, task, res):
        if args.quiet:
            return
        crit = res['critical']
        txt = f'{crit * 1e3:.2f} mN' if math.isfinite(crit) else 'not crossed'
        err = f' ERROR {res["error"]}' if res.get('error') else ''
        print(f'[{done}/{total}] {name} = {task.tag:.6g}: {txt}, before: {res["label"]} '
              f'({res["wall"]:.1f} s, {time.perf_counter() - t0:.0f} s total){err}',
              file=sys.stderr, flush=True)

    if jobs == 1:
        results = run_sweep(tasks, None, progress)
    else:
        with ProcessPoolExecutor(max_workers=jobs) as ex:
            results = run_sweep(tasks, ex, progress)
    path = Path(args.csv)
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open('w', newline='') as fh:
        w = csv.writer(fh)
        w.writerow(CRITICAL_HEADER)
        for v, r in zip(values, results):
            lab = paper_label(r['label']) if args.paper_labels else r['label']
            w.writerow([repr(float(v)), repr(float(r['critical'])), int(r['crossed']), lab,
                        family_of_label(r['label']), repr(float(r['P_d_before'])), r['n_runs'],
                        f'{r["wall"]:.3f}', r.get('error', '')])
    n_err = sum(1 for r in results if r.get('error'))
    print(f'{len(results)} points in {time.perf_counter() - t0:.1f} s; wrote {path}'
          + (f'; {n_err} failed (see the error column)' if n_err else ''))
    if args.plot:
        title = f'{settings.frequency:g} Hz, D = {settings.duty:g}'
        print(f'wrote {plot_critical_force(name, values, results, args.plot, title)}')
    return 1 if n_err == len(results) else 0


def register(sub) -> None:
    """Add ``bifurcation`` and ``critical-force`` to the ``capsule-ros`` subparsers."""

    p = sub.add_parser('bifurcation', help='forward continuation in P_d up to the fold crossing '
                                           '(Poincare section of v_r, Figs. 9-10)')
    add_config(p)
    p.add_argument('--from', dest='pd_from', type=finite, required=True, metavar='PD0',
                   help='first P_d [N]')
    p.add_argument('--to', dest='pd_to', type=finite, required=True, metavar='PD1',
                   help='last P_d [N] (the continuation stops earlier at the crossing)')
    p.add_argument('--step', dest='pd_step', type=positive, required=True, metavar='DPD',
                   help='P_d step [N]')
    _add_excitation(p)
    p.add_argument('--csv', metavar='OUT.csv', help='CSV: ' + ','.join(BIFURCATION_HEADER))
    p.add_argument('--plot', metavar='OUT.png', help='bifurcation diagram')
    p.add_argument('--paper-labels', action='store_true',
                   help="write labels in the paper's order (front and rear counts swapped, "
                        'see docs/sec33.md)')
    p.add_argument('--portrait', type=finite, action='append', default=[], metavar='PD',
                   help='also draw the steady time series and phase portrait at the computed '
                        'P_d nearest PD [N] (repeatable; Figs. 9b-e)')
    p.add_argument('--portrait-plot', metavar='OUT.png',
                   help='file of the --portrait figure (default: <plot>-portraits.png)')
    p.add_argument('--crossing-plot', metavar='OUT.png',
                   help='x_c, x_m against t just under the critical force (steady) and at it '
                        '(the crossing run) (Fig. 8b/c)')
    p.add_argument('--quiet', action='store_true', help='no progress lines')
    p.set_defaults(func=cmd_bifurcation)

    p = sub.add_parser('critical-force', help='critical driven force against a fold or tissue '
                                              'parameter (Figs. 8a, 11a, 12a, 13a)')
    add_config(p)
    p.add_argument('--vary', nargs=4, required=True, metavar=('NAME', 'FROM', 'TO', 'STEP'),
                   help='parameter (SI): ' + ', '.join(VARY_NAMES)
                        + ' or any other scalar model parameter (spring.stiffness, ...); '
                          'folds.* change the studied (first) fold')
    p.add_argument('--pd-from', type=finite, default=5e-3, metavar='N',
                   help='first P_d of each continuation [N] (default 5e-3)')
    p.add_argument('--pd-to', type=finite, default=100e-3, metavar='N',
                   help='give up above this P_d [N] (default 0.1)')
    p.add_argument('--pd-step', type=positive, default=0.2e-3, metavar='N',
                   help='P_d step [N] (default 2e-4)')
    p.add_argument('--coarse-step', type=finite, default=0.0, metavar='N',
                   help='coarse-to-fine search: coarse P_d step [N], a multiple of --pd-step '
                        '(default 0: the paper method, every step)')
    _add_excitation(p)
    p.add_argument('--jobs', type=int, default=0, metavar='N',
                   help='worker processes (default: the core count)')
    p.add_argument('--csv', required=True, metavar='OUT.csv', help='CSV: ' + ','.join(CRITICAL_HEADER))
    p.add_argument('--plot', metavar='OUT.png', help='critical boundary coloured by class')
    p.add_argument('--paper-labels', action='store_true',
                   help="labels in the paper's order (front and rear counts swapped)")
    p.add_argument('--quiet', action='store_true', help='no progress lines')
    p.set_defaults(func=cmd_critical_force)
