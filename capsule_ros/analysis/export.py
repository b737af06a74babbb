"""Decoded messages -> CSV: every field flattened to a column (``capsule-ros analyze --csv-topics``)."""
from __future__ import annotations

import csv
import os
from pathlib import Path
from typing import Any, Sequence

__all__ = ['flatten_message', 'write_topic_csv']


def flatten_message(msg: Any, prefix: str = '', out: dict[str, Any] | None = None) -> dict[str, Any]:
    """``{dotted.field: value}`` of a decoded message.

    Nested messages become dotted names, sequences ``field[i]``; a message with a
    ``name`` string list (JointState) names the elements of its same-length
    sequences by those names (``position.x_c``).
    """
    if out is None:
        out = {}
    slots = getattr(type(msg), '__slots__', None)
    if slots is None:
        out[prefix or 'value'] = msg
        return out
    labels = None
    names = getattr(msg, 'name', None) if 'name' in slots else None
    if isinstance(names, (list, tuple)) and all(isinstance(n, str) for n in names):
        labels = list(names)
    for slot in slots:
        value = getattr(msg, slot)
        key = f'{prefix}.{slot}' if prefix else slot
        if isinstance(value, (list, tuple)) or hasattr(value, 'tobytes'):
            seq = list(value)
            if slot == 'name' and labels is not None:
                out[key] = ';'.join(seq)
                continue
            use = labels if labels is not None and len(labels) == len(seq) else None
            for i, item in enumerate(seq):
                sub = f'{key}.{use[i]}' if use else f'{key}[{i}]'
                if getattr(type(item), '__slots__', None) is not None:
                    flatten_message(item, sub, out)
                else:
                    out[sub] = item
        elif isinstance(value, (bytes, bytearray)):
            out[key] = value.hex()
        elif getattr(type(value), '__slots__', None) is not None:
            flatten_message(value, key, out)
        else:
            out[key] = value
    return out


def write_topic_csv(path: str | os.PathLike, messages: Sequence[tuple[int, Any]]) -> tuple[Path, int]:
    """CSV of ``(log_ns, msg)`` pairs: ``log_time_ns`` then the flattened fields (raw CDR as
    ``raw_cdr`` hex for a message that could not be decoded).  Returns (path, rows)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    flat = [flatten_message(m) if not isinstance(m, (bytes, bytearray)) else {'raw_cdr': m.hex()}
            for _, m in messages]
    columns: dict[str, None] = {}
    for row in flat:
        for k in row:
            columns.setdefault(k, None)
    with path.open('w', newline='') as fh:
        w = csv.writer(fh)
        w.writerow(['log_time_ns', *columns])
        for (log_ns, _), row in zip(messages, flat):
            w.writerow([log_ns, *(_cell(row.get(k, '')) for k in columns)])
    return path, len(flat)


def _cell(v: Any) -> Any:
    if isinstance(v, float):
        return repr(v)
    if isinstance(v, bool):
        return int(v)
    return v
