"""Strict JSON for the whole package: numpy to Python, every non-finite float to null.

``json.dumps`` writes ``NaN`` and ``Infinity`` literals by default, which strict parsers
(``json.loads(..., parse_constant=...)`` refusing them, JavaScript, jq) reject. `json_safe`
turns a value of nested dicts, lists, tuples, numpy arrays and scalars into one the standard
allows; `dumps` writes it with ``allow_nan=False`` so a literal can never slip through.
"""

from __future__ import annotations

from collections.abc import Mapping
import json
import math
from typing import Any

import numpy as np

__all__ = ['dumps', 'json_safe']


def json_safe(value: Any) -> Any:
    """``value`` as plain JSON data: numpy arrays and scalars as Python lists and numbers,
    tuples as lists, every non-finite float (nan, +-inf) as None; mapping keys as str."""
    if isinstance(value, np.ndarray):
        return json_safe(value.tolist())
    if isinstance(value, np.generic):
        return json_safe(value.item())
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, Mapping):
        return {str(k): json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(v) for v in value]
    return value


def dumps(value: Any, **kwargs: Any) -> str:
    """``json.dumps`` of `json_safe` (value); objects JSON does not know are written as str."""
    kwargs.setdefault('default', str)
    return json.dumps(json_safe(value), allow_nan=False, **kwargs)
