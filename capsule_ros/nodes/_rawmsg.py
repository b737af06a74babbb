"""Fast publishing (and reading) of fixed-layout messages as serialized CDR bytes.

``rclpy`` publishes ``bytes`` as an already serialized message.  For a message
whose layout does not change between ticks (same frame_id, same sequence
lengths) the serialized form is a constant byte template with a few numbers
at fixed offsets.  :class:`RawTemplate` finds those offsets once, by
serializing the message with sentinel values through
``rclpy.serialization.serialize_message``, and then packs new values with a
single ``struct.pack`` -- about half the cost of ``publish(msg)``, and the
subscribers receive ordinary messages.
"""
from __future__ import annotations

import operator
import struct
from typing import Any, Sequence

from rclpy.serialization import deserialize_message, serialize_message

__all__ = ['RawTemplate', 'clock_ns', 'wrench_stamp_force_x']

_CLOCK_LE = struct.Struct('<iI')
_CLOCK_BE = struct.Struct('>iI')


def clock_ns(data: bytes) -> int:
    """Nanoseconds of a CDR-serialized rosgraph_msgs/Clock (either byte order)."""
    sec, nsec = (_CLOCK_LE if data[1] & 1 else _CLOCK_BE).unpack_from(data, 4)
    return sec * 1_000_000_000 + nsec


_U32 = {True: struct.Struct('<I'), False: struct.Struct('>I')}
_F64 = {True: struct.Struct('<d'), False: struct.Struct('>d')}


def wrench_stamp_force_x(data: bytes) -> tuple[int, int, float]:
    """(header.stamp.sec, header.stamp.nanosec, wrench.force.x) of a CDR-serialized
    geometry_msgs/WrenchStamped, read in place (no message object: a flood of them costs little).

    Layout after the 4-byte encapsulation header: int32 sec, uint32 nanosec, the frame_id string
    (uint32 length with its NUL, the bytes), padding to 8 (CDR aligns to the start of the data),
    then force x, y, z and torque x, y, z as float64.  ValueError if ``data`` is too short.
    """
    le = bool(data[1] & 1)
    sec, nsec = (_CLOCK_LE if le else _CLOCK_BE).unpack_from(data, 4)
    (n,) = _U32[le].unpack_from(data, 12)
    rel = 12 + n            # offset in the data, after the string
    rel = (rel + 7) & ~7    # float64 alignment
    try:
        (fx,) = _F64[le].unpack_from(data, 4 + rel)
    except struct.error:
        raise ValueError(f'a WrenchStamped of {len(data)} bytes is too short') from None
    return sec, nsec, fx


def _resolve(msg: Any, path: str) -> tuple[Any, str]:
    *parents, leaf = path.split('.')
    obj = msg
    for p in parents:
        obj = getattr(obj, p)
    return obj, leaf


class RawTemplate:
    """Serialized ``msg`` with writable fields ``fields`` = [(path, kind)], kind 'i', 'I' or 'd'.

    A path may end in ``[n]`` for element n of a float64 sequence (the sequence
    must already have its final length in ``msg``).
    """

    def __init__(self, msg: Any, fields: Sequence[tuple[str, str]]) -> None:
        self.msg_type = type(msg)
        sentinels: list[bytes] = []
        for k, (path, kind) in enumerate(fields):
            if kind == 'd':
                value: Any = 1.2345678901234567e-277 * (k + 3)
            elif kind in ('i', 'I'):
                value = 0x5A3C0000 + 7 * k + 1
            else:
                raise ValueError(f'unknown field kind {kind!r}')
            sentinels.append(struct.pack('<' + kind, value))
            self._assign(msg, path, value)
        data = serialize_message(msg)
        if data[:2] != b'\x00\x01':
            raise ValueError('expected little-endian CDR')
        offsets = []
        for (path, _kind), pat in zip(fields, sentinels):
            off = data.find(pat)
            if off < 0 or data.find(pat, off + 1) >= 0:
                raise ValueError(f'cannot locate field {path} in the serialized message')
            offsets.append(off)
        order = sorted(range(len(fields)), key=offsets.__getitem__)
        fmt = ['<']
        pos = 0
        args_layout: list[Any] = []
        for idx in order:
            off = offsets[idx]
            if off > pos:
                fmt.append(f'{off - pos}s')
                args_layout.append(data[pos:off])
            kind = fields[idx][1]
            fmt.append(kind)
            args_layout.append(idx)
            pos = off + struct.calcsize('<' + kind)
        if pos < len(data):
            fmt.append(f'{len(data) - pos}s')
            args_layout.append(data[pos:])
        self._struct = struct.Struct(''.join(fmt))
        self._n = len(fields)
        # args = values + constants, reordered by one C-level itemgetter
        self._consts = tuple(a for a in args_layout if not isinstance(a, int))
        perm, c = [], 0
        for a in args_layout:
            if isinstance(a, int):
                perm.append(a)
            else:
                perm.append(self._n + c)
                c += 1
        self._perm = operator.itemgetter(*perm) if len(perm) > 1 else (lambda v: (v[perm[0]],))
        self.size = len(data)

    @staticmethod
    def _assign(msg: Any, path: str, value: Any) -> None:
        if path.endswith(']'):
            base, idx = path[:-1].split('[')
            obj, leaf = _resolve(msg, base)
            seq = getattr(obj, leaf)
            seq[int(idx)] = value
        else:
            obj, leaf = _resolve(msg, path)
            setattr(obj, leaf, value)

    def pack(self, *values: Any) -> bytes:
        """Serialized message with field ``k`` = ``values[k]`` (fields in the constructor's order)."""
        return self._struct.pack(*self._perm(values + self._consts))

    def decode(self, data: bytes) -> Any:
        return deserialize_message(data, self.msg_type)
