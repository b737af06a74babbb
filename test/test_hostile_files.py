"""Files that are well-formed but hold what the code did not expect (issue 17 "O").

* a sweep CSV resumed with rows whose cells the sweep never writes (``critical_P_d`` NaN with
  ``crossed=1``, ``crossed=7``, ``n_runs=-3``, an unknown label ...) or keyed off the grid;
* recordings with several channels on one topic (two JointState channels and a String one on
  ``/capsule/state``): reading, summary and the analysis per (topic, type).
"""
from __future__ import annotations

import csv
import math
import warnings
from pathlib import Path

import numpy as np
import pytest
from helpers import csv_rows

from capsule_ros.analysis.sweep_csv import SweepCSV, check_row
from capsule_ros.cli.sec33 import CRITICAL_HEADER, MAP_COLUMNS

SETTINGS = {'format': 'test', 'a': 1}
#: a row as critical-force writes it (the value 0.15 of tissue.friction, QUICK search)
GOOD = {'value': '0.1', 'critical_P_d': '0.023', 'crossed': '1', 'label_before': 'irregular',
        'family': 'irregular', 'P_d_before': '0.022', 'n_runs': '9', 'wall_s': '2.887', 'error': ''}


def _sweep_file(path: Path, rows: list[dict[str, str]]) -> Path:
    """A critical-force CSV with its settings file, holding ``rows`` as they are."""
    with SweepCSV(path, CRITICAL_HEADER, ['value'], SETTINGS) as s:
        s.append([GOOD[c] for c in CRITICAL_HEADER])
    with path.open('w', newline='') as fh:
        w = csv.DictWriter(fh, CRITICAL_HEADER)
        w.writeheader()
        w.writerows(rows)
    return path


# ------------------------------------------------------------------ sweep CSV: every cell
@pytest.mark.parametrize('cells, words', [
    ({'critical_P_d': 'nan'}, "critical_P_d 'nan' with crossed=1"),
    ({'critical_P_d': '-5'}, "critical_P_d '-5' with crossed=1"),
    ({'critical_P_d': 'inf'}, "critical_P_d 'inf' with crossed=1"),
    ({'critical_P_d': 'lots'}, "critical_P_d 'lots' is not a number"),
    ({'crossed': '7'}, "crossed '7' is neither 0 nor 1"),
    ({'crossed': '0'}, "critical_P_d '0.023' with crossed=0 (not crossed) is not nan"),
    ({'n_runs': '-3'}, "n_runs '-3' is not a count"),
    ({'n_runs': '2.5'}, "n_runs '2.5' is not a count"),
    ({'label_before': 'P-banana'}, "label_before 'P-banana' is not a motion class"),
    ({'label_before': 'P-0-1-1', 'family': 'other'}, "label_before 'P-0-1-1'"),
    ({'family': 'period-1'}, "family 'period-1' is not that of label_before 'irregular'"),
    ({'P_d_before': 'nan'}, "P_d_before 'nan' is not a force >= 0"),
    ({'P_d_before': '0.03'}, "P_d_before '0.03' is not below critical_P_d '0.023'"),
    ({'wall_s': '-1'}, "wall_s '-1' is not a time >= 0"),
])
def test_a_resumed_row_with_a_bad_cell_runs_again_and_is_said(tmp_path, capsys, cells, words):
    path = _sweep_file(tmp_path / 's.csv', [{**GOOD, **cells}, {**GOOD, 'value': '0.2'}])
    capsys.readouterr()
    again = SweepCSV(path, CRITICAL_HEADER, ['value'], SETTINGS, resume=True)
    assert not again.done([0.1]), 'a row with a bad cell is not done'
    assert again.done([0.2])
    again.done([0.1])                                    # asked twice: said once
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith('s.csv line 2 (value = 0.1): ') and words in err[0] \
        and err[0].endswith('the point runs again'), err
    with again:
        again.append([GOOD[c] for c in CRITICAL_HEADER])  # the point run again
    again.finish()
    assert csv_rows(path) == [GOOD, {**GOOD, 'value': '0.2'}]


def test_rows_off_the_grid_are_dropped_and_said(tmp_path, capsys):
    rows = [{**GOOD, 'value': v} for v in ('nan', '0.1', 'inf', 'x', '0.9', '0.2')]
    path = _sweep_file(tmp_path / 's.csv', rows)
    capsys.readouterr()
    again = SweepCSV(path, CRITICAL_HEADER, ['value'], SETTINGS, resume=True)
    said = capsys.readouterr().err.strip().splitlines()
    assert said == ["s.csv line 2 (value = 'nan'): not a point of the grid; dropped",
                    "s.csv line 4 (value = 'inf'): not a point of the grid; dropped",
                    "s.csv line 5 (value = 'x'): not a point of the grid; dropped"]
    assert [again.done([v]) for v in (0.1, 0.2, 0.3)] == [True, True, False]
    with again:
        again.append([{**GOOD, 'value': '0.3'}[c] for c in CRITICAL_HEADER])
    again.finish()
    assert capsys.readouterr().err.strip().splitlines() == [
        's.csv line 6 (value = 0.9): not a point of the grid of this sweep; dropped']
    assert [r['value'] for r in csv_rows(path)] == ['0.1', '0.2', '0.3']


def test_declare_grid_says_everything_at_once(tmp_path, capsys):
    path = _sweep_file(tmp_path / 's.csv', [{**GOOD, 'crossed': '7'}, {**GOOD, 'value': '0.9'}])
    capsys.readouterr()
    again = SweepCSV(path, CRITICAL_HEADER, ['value'], SETTINGS, resume=True)
    again.declare_grid([(0.1,), (0.2,)])
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and "crossed '7'" in err[0] and 'value = 0.9' in err[1] and 'dropped' in err[1]
    assert not again.done([0.1]) and not again.done([0.2])


def test_check_row_takes_what_the_sweep_writes():
    assert check_row(GOOD, ['value']) is None
    not_crossed = {**GOOD, 'critical_P_d': 'nan', 'crossed': '0'}
    assert check_row(not_crossed, ['value']) is None
    first = {**GOOD, 'label_before': 'none', 'family': 'none', 'P_d_before': 'nan', 'n_runs': '1'}
    assert check_row(first, ['value']) is None        # crossed at the first value
    paper = {**GOOD, 'label_before': 'P-1-2-0', 'family': 'period-1'}
    assert check_row(paper, ['value']) is None
    # a map's row: two key columns, cpu_s
    row = {'a': '1.0', 'b': '2.0', **{c: GOOD.get(c, '0.5') for c in MAP_COLUMNS}}
    assert check_row(row, ['a', 'b']) is None
    assert 'cpu_s' in check_row({**row, 'cpu_s': '-2'}, ['a', 'b'])
    assert "b 'nan'" in check_row({**row, 'b': 'nan'}, ['a', 'b'])
