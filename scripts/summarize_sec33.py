#!/usr/bin/env python3
"""Markdown summary of the CSVs of scripts/make_sec33_figures.sh (used for docs/sec33.md).

Bifurcation CSVs: the sequence of classes against P_d ("P-1-2-0 5.0-18.2; ...").
Critical-force CSVs: value -> critical P_d (class before crossing).
2-D map CSVs (two varied parameters): a Markdown table of the critical P_d [mN] with the
family of the class before crossing (1 = period-1, 2 = period-2, i = irregular, o = other).
Usage: python scripts/summarize_sec33.py CSVDIR
"""
from __future__ import annotations

import csv
import sys
from pathlib import Path

UNITS = {'height': (1e3, 'mm'), 'width': (1e3, 'mm'), 'thickness': (1e3, 'mm'),
         'modulus': (1e-3, 'kPa')}


def bifurcation(path: Path) -> str:
    seq: list[list] = []
    with path.open() as fh:
        for r in csv.DictReader(fh):
            pd = float(r['P_d']) * 1e3
            lab = 'crossed' if r['crossed'] == '1' else r['label']
            if seq and seq[-1][0] == lab:
                seq[-1][2] = pd
            elif not seq or seq[-1][2] != pd:
                seq.append([lab, pd, pd])
    return '; '.join(f'{l} {a:.1f}' + (f'-{b:.1f}' if b != a else '') for l, a, b in seq)


def critical(path: Path) -> str:
    key = path.stem.split('-')[-1]
    fac, unit = UNITS.get(key, (1.0, 'SI'))
    out = []
    with path.open() as fh:
        for r in csv.DictReader(fh):
            out.append(f"{float(r['value']) * fac:g} {unit}: {float(r['critical_P_d']) * 1e3:.1f} mN "
                       f"({r['label_before']})")
    return '; '.join(out)


FAMILY_MARK = {'period-1': '1', 'period-2': '2', 'irregular': 'i', 'other': 'o', 'none': '-'}


def parameter_name(name: str) -> tuple[float, str]:
    key = {'folds.height': 'height', 'folds.half_width': 'width', 'tissue.thickness': 'thickness',
           'tissue.young_modulus': 'modulus'}.get(name, '')
    return UNITS.get(key, (1.0, 'SI'))


def map_table(path: Path) -> str:
    with path.open() as fh:
        rows = list(csv.DictReader(fh))
    a, b = list(rows[0])[:2]
    fa, ua = parameter_name(a)
    fb, ub = parameter_name(b)
    xs = sorted({float(r[a]) for r in rows})
    ys = sorted({float(r[b]) for r in rows})
    cell = {(float(r[a]), float(r[b])): r for r in rows}
    out = [f'| {a} [{ua}] \\ {b} [{ub}] | ' + ' | '.join(f'{y * fb:g}' for y in ys) + ' |',
           '|---' * (len(ys) + 1) + '|']
    for x in xs:
        cells = []
        for y in ys:
            r = cell.get((x, y))
            cells.append('' if r is None else
                         f"{float(r['critical_P_d']) * 1e3:.1f} {FAMILY_MARK.get(r['family'], '?')}")
        out.append(f'| {x * fa:g} | ' + ' | '.join(cells) + ' |')
    return '\n'.join(out)


def main() -> int:
    d = Path(sys.argv[1])
    for path in sorted(d.glob('*.csv')):
        with path.open() as fh:
            header = fh.readline()
        if header.startswith('value,'):
            print(f'- `{path.name}`: {critical(path)}')
        elif 'critical_P_d' in header:
            print(f'- `{path.name}`:\n\n{map_table(path)}\n')
        else:
            print(f'- `{path.name}`: {bifurcation(path)}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
