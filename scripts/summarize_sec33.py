#!/usr/bin/env python3
"""Markdown summary of the CSVs of scripts/make_sec33_figures.sh (used for docs/sec33.md).

Bifurcation CSVs: the sequence of classes against P_d ("P-1-2-0 5.0-18.2; ...").
Critical-force CSVs: value -> critical P_d (class before crossing).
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


def main() -> int:
    d = Path(sys.argv[1])
    for path in sorted(d.glob('*.csv')):
        with path.open() as fh:
            header = fh.readline()
        text = critical(path) if header.startswith('value,') else bifurcation(path)
        print(f'- `{path.name}`: {text}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
