"""Checks of user input that the whole suite shares, each raising one clear ``ValueError``.

An integer setting takes a Python ``int`` or a NumPy integer (``np.int64`` from an array), never a
``bool`` (``True`` is an ``int`` to Python, and ``frame_skip=True`` is a mistake, not 1).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np


def check_int(name: str, value: Any, least: int | None = None) -> int:
    """``value`` as an ``int``, or ``ValueError("NAME must be an int >= LEAST, got VALUE")``."""
    integer = isinstance(value, (int, np.integer)) and not isinstance(value, bool)
    if not integer or (least is not None and value < least):
        bound = "" if least is None else f" >= {least}"
        raise ValueError(f"{name} must be an int{bound}, got {value!r}")
    return int(value)


def check_number(name: str, value: Any, low: float | None = None, high: float | None = None) -> float:
    """``value`` as a finite ``float`` in ``[low, high]`` (either end open when None), or
    ``ValueError("NAME must be a number in [LOW, HIGH], got VALUE")``."""
    ok = isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool)
    ok = ok and math.isfinite(float(value))
    ok = ok and (low is None or float(value) >= low) and (high is None or float(value) <= high)
    if not ok:
        if low is not None and high is not None:
            where = f" in [{low:g}, {high:g}]"
        elif low is not None:
            where = f" >= {low:g}"
        elif high is not None:
            where = f" <= {high:g}"
        else:
            where = ""
        raise ValueError(f"{name} must be a finite number{where}, got {value!r}")
    return float(value)
