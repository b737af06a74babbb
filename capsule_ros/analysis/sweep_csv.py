"""The CSV of a sweep, written as it runs and resumable.

Each finished point is appended as one row and flushed at once, so a sweep killed
at any moment keeps every point it finished.  Beside ``OUT.csv`` the file
``OUT.csv.settings.json`` holds what the points depend on (model parameters,
continuation settings, search, the varied names); a sweep *resumed* on ``OUT.csv``
must have the same, else it is refused, and it skips the points that are already
in the file without an error (points that failed are run again).  When the sweep
completes, the file is rewritten in grid order, one row per point (the last one
written for it).
"""
from __future__ import annotations

import csv
import io
import json
import os
import tempfile
from pathlib import Path
from typing import Any, Mapping, Sequence

from ..model.params import ParameterError

__all__ = ['SweepCSV', 'settings_path', 'SETTINGS_SUFFIX']

SETTINGS_SUFFIX = '.settings.json'


def settings_path(path: str | Path) -> Path:
    """``OUT.csv`` -> ``OUT.csv.settings.json``."""
    path = Path(path)
    return path.with_name(path.name + SETTINGS_SUFFIX)


def _plain(obj: Any) -> Any:
    """The JSON form of ``obj`` (what reading the settings file back gives)."""
    return json.loads(json.dumps(obj))


def _differences(old: Any, new: Any, prefix: str = '') -> list[str]:
    if isinstance(old, dict) and isinstance(new, dict):
        out = []
        for k in sorted(set(old) | set(new)):
            out += _differences(old.get(k), new.get(k), f'{prefix}{k}.')
        return out
    return [] if old == new else [f'{prefix[:-1]} {old!r} -> {new!r}']


def _write_atomic(path: Path, text: str) -> None:
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name, suffix='.tmp')
    try:
        with os.fdopen(fd, 'w', newline='') as fh:
            fh.write(text)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


class SweepCSV:
    """Rows keyed by the values of ``key_columns`` (floats), appended as they come.

    Constructing it only reads: with ``resume`` and an existing file, the settings
    must equal ``settings`` (else :class:`ParameterError`) and its rows are kept.
    :meth:`open` then starts writing: appending to the resumed file, or a new file
    (an existing one replaced).
    """

    def __init__(self, path: str | Path, header: Sequence[str], key_columns: Sequence[str],
                 settings: Mapping[str, Any], resume: bool = False) -> None:
        self.path = Path(path)
        self.header = list(header)
        self.key_columns = list(key_columns)
        self.settings = _plain(dict(settings))
        self.rows: dict[tuple[float, ...], dict[str, str]] = {}
        self.resumed = resume and self.path.exists()
        self._keep = 0            # bytes of the resumed file to keep (up to its last full row)
        self._fh = None
        if self.resumed:
            self._load()

    def _load(self) -> None:
        side = settings_path(self.path)
        try:
            stored = json.loads(side.read_text())
        except FileNotFoundError:
            raise ParameterError(f'cannot resume {self.path}: no settings file {side.name} beside '
                                 'it (start the sweep without --resume)') from None
        except (OSError, ValueError) as exc:
            raise ParameterError(f'cannot resume {self.path}: unreadable {side.name}: {exc}') from None
        diff = _differences(stored, self.settings)
        if diff:
            shown = '; '.join(diff[:4]) + (f'; and {len(diff) - 4} more' if len(diff) > 4 else '')
            raise ParameterError(f'cannot resume {self.path}: the settings differ from those it '
                                 f'was made with: {shown}')
        try:
            data = self.path.read_bytes()
        except OSError as exc:
            raise ParameterError(f'cannot resume {self.path}: {exc}') from None
        data = data[:data.rfind(b'\n') + 1]        # a row cut short by a kill is dropped
        self._keep = len(data)
        lines = data.decode(errors='replace').splitlines()
        if not lines or next(csv.reader(lines[:1])) != self.header:
            raise ParameterError(f'cannot resume {self.path}: its header is not '
                                 f'{",".join(self.header)}')
        for row in csv.DictReader(lines):
            try:
                self.rows[self.key(row)] = row
            except (KeyError, TypeError, ValueError):
                continue                            # a damaged row: its point runs again

    def open(self) -> 'SweepCSV':
        """Start writing (idempotent)."""
        if self._fh is not None:
            return self
        self.path.parent.mkdir(parents=True, exist_ok=True)
        if self.resumed:
            os.truncate(self.path, self._keep)
            self._fh = self.path.open('a', newline='')
        else:
            _write_atomic(settings_path(self.path), json.dumps(self.settings, indent=1) + '\n')
            self._fh = self.path.open('w', newline='')
            csv.writer(self._fh).writerow(self.header)
            self._fh.flush()
        self._writer = csv.writer(self._fh)
        return self

    def key(self, row: Mapping[str, str]) -> tuple[float, ...]:
        return tuple(float(row[c]) for c in self.key_columns)

    def done(self, key: Sequence[float]) -> bool:
        """True when the point is in the file without an error."""
        row = self.rows.get(tuple(float(v) for v in key))
        return row is not None and not row.get('error')

    def append(self, values: Sequence[Any]) -> dict[str, str]:
        """Write one row (``str`` of each value) and flush it to the file."""
        self.open()
        cells = [str(v) for v in values]
        if len(cells) != len(self.header):
            raise ValueError(f'a row needs {len(self.header)} values, got {len(cells)}')
        self._writer.writerow(cells)
        self._fh.flush()
        row = dict(zip(self.header, cells))
        self.rows[self.key(row)] = row
        return row

    def close(self) -> None:
        if self._fh is not None and not self._fh.closed:
            self._fh.close()

    def finish(self) -> None:
        """Close, and rewrite the file in key order with one row per point."""
        self.close()
        lines = [self.header] + [[row.get(c, '') for c in self.header]
                                 for _, row in sorted(self.rows.items())]
        buf = io.StringIO(newline='')
        csv.writer(buf).writerows(lines)
        _write_atomic(self.path, buf.getvalue())

    def __enter__(self) -> 'SweepCSV':
        return self.open()

    def __exit__(self, *exc) -> None:
        self.close()
