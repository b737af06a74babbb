"""Value checks shared by every layer (no ROS): one definition of "a usable number"."""
from __future__ import annotations

import math
from typing import Any

__all__ = ['finite_float']


def finite_float(value: Any) -> float | None:
    """``float(value)`` when it is a finite real number (int or float, not bool), else None."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return None
    try:
        value = float(value)
    except OverflowError:   # an int beyond the float range
        return None
    return value if math.isfinite(value) else None
