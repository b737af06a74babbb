"""argparse value types shared by the command lines: finite numbers, refused with a message."""
from __future__ import annotations

import argparse
import math

__all__ = ['finite', 'positive', 'nonneg', 'positive_int', 'within', 'check_workload']


def finite(text: str) -> float:
    """A finite float."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'not a number: {text!r}') from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f'must be finite, got {text!r}')
    return value


def positive(text: str) -> float:
    """A finite float > 0."""
    value = finite(text)
    if value <= 0:
        raise argparse.ArgumentTypeError(f'must be > 0, got {text!r}')
    return value


def nonneg(text: str) -> float:
    """A finite float >= 0."""
    value = finite(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f'must be >= 0, got {text!r}')
    return value


def positive_int(text: str) -> int:
    """An integer >= 1."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'not an integer: {text!r}') from None
    if value < 1:
        raise argparse.ArgumentTypeError(f'must be >= 1, got {text!r}')
    return value


def within(lo: float, hi: float):
    """An argparse type: a finite float in [lo, hi]."""
    def check(text: str) -> float:
        value = finite(text)
        if not lo <= value <= hi:
            raise argparse.ArgumentTypeError(f'must be in [{lo:g}, {hi:g}], got {text!r}')
        return value
    check.__name__ = f'number in [{lo:g}, {hi:g}]'
    return check


def check_workload(what: str, count: float, limit: float, hint: str = '') -> int:
    """Refuse, before any work starts, a job of more than ``limit`` units (ParameterError)."""
    from ..model.params import ParameterError
    if not count <= limit:   # also NaN
        raise ParameterError(f'{what}: {count:.3g} is more than this command does in one run '
                             f'(at most {limit:.3g}){"; " + hint if hint else ""}')
    return int(count)
